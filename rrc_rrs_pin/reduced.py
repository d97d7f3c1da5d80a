"""Reduced-coordinate simulation of the 2-RRC/1-RRS: the platform pose is the state.

The state is x = (x_p, z_p, gamma) [m, m, rad] and its rate x_dot. The closed
form gives the tree configuration q(x), H = dq/dx and the tree acceleration
a0 at x_ddot = 0, so that a = H x_ddot + a0 satisfies the closures exactly
(no drift, no projection). Projecting the tree's equations of motion on H
removes the closure reactions (J_c H = 0):

    (H^T M H) x_ddot = (S H)^T tau - H^T rnea(q, v, a0).

Two routes evaluate the right-hand terms:

- ``route="closed_form"`` (default): H^T M H and H^T rnea from the legs'
  Lagrangian in scalar maths (see ``_reduced_terms``), no Pinocchio call;
- ``route="pinocchio"``: ``pin.crba`` and ``pin.rnea`` of the URDF tree, the
  formulation above term by term, as the cross-check.

The generic constrained simulator ``dynamics.simulate`` stays the reference:
tests/test_reduced.py checks this one against it.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from . import _reduced_terms as terms
from . import kinematics
from .dynamics import Simulation, TorqueLaw
from .errors import ClosureError, ParameterError, SingularConfigurationError, UnreachablePoseError
from .model import Mechanism
from .working_modes import PAPER_MODE, WorkingMode

INTEGRATORS = ("rk4", "euler")
"""Classical RK4, or semi-implicit (symplectic) Euler: x_dot += dt x_ddot, then x += dt x_dot."""

ROUTES = ("closed_form", "pinocchio")

STATE_TOLERANCE = 1e-9
"""Largest |q - q(x)| [rad, m] or |v - H x_dot| [rad/s, m/s] accepted by :func:`reduced_state`."""

LEG_COORDINATES = ("theta1", "theta2", "theta3", "alpha1", "alpha2", "alpha3", "x_p", "z_p", "gamma")
"""The columns of :func:`tree_map`: y = (theta, alpha, pose)."""


def tree_map(mech: Mechanism) -> np.ndarray:
    """T, shape (nq, 9), with q = T y for y = (theta, alpha, x_p, z_p, gamma) (:data:`LEG_COORDINATES`).

    ``kinematics.tree_vector`` is linear in (theta, alpha, pose), so its
    images of the unit vectors are T's columns; the same T maps rates and
    accelerations.
    """
    eye = np.eye(len(LEG_COORDINATES))
    return kinematics.tree_vector(mech, eye[:, 0:3], eye[:, 3:6], eye[:, 6:9]).T


def _pose_text(x) -> str:
    return "(x_p, z_p, gamma) = ({:.6g}, {:.6g}, {:.6g})".format(*x)


def _leg_failure(failure: terms.OutOfReach, x, t: float) -> Exception:
    leg, margin, sin_knee = failure.args
    where = f"{_pose_text(x)} at t = {t:.6g} s"
    if np.isfinite(sin_knee):
        return SingularConfigurationError(
            f"leg {leg} is stretched or folded at {where}: |sin(alpha - theta)| = {sin_knee:.3g} "
            f"< {terms.SIN_KNEE_TOLERANCE:g}; the simulation cannot continue through a singularity"
        )
    if not np.all(np.isfinite(x)):
        return ParameterError(f"the simulated state became non-finite at t = {t:.6g} s (gains too high for dt?)")
    return UnreachablePoseError(
        f"leg {leg} cannot reach {where}: the platform left the workspace (1 - |cos kappa| = {margin:.3g})",
        leg=leg, pose=x, excess=-margin, time=t,
    )


def reduced_state(mech: Mechanism, q, v, mode: WorkingMode = PAPER_MODE) -> tuple[np.ndarray, np.ndarray]:
    """The reduced state (x, x_dot) of a tree state (q, v) on the closures.

    Args:
        mech: the mechanism.
        q, v: tree configuration and velocity, shapes (nq,), (nv,).
        mode: the working mode q is in.

    Returns:
        x (3,) [m, m, rad] and x_dot (3,) [m/s, m/s, rad/s].

    Raises:
        ClosureError: when q is not the closed-form configuration of its pose
            in ``mode`` or v is not a closure-consistent velocity (above
            :data:`STATE_TOLERANCE`).
    """
    q, v = np.asarray(q, dtype=float), np.asarray(v, dtype=float)
    x = kinematics.platform_pose(mech, q)
    off = float(np.max(np.abs(kinematics.inverse_kinematics(mech, x, mode).q - q)))
    if not off <= STATE_TOLERANCE:
        raise ClosureError(
            f"q is {off:.3g} away from the closed-form configuration of its pose {_pose_text(x)} in mode {mode}; "
            f"a reduced state needs q on the closures (tolerance {STATE_TOLERANCE:g})",
            residual=off, tolerance=STATE_TOLERANCE,
        )
    H = velocity_map(mech, x, mode)
    xd = np.linalg.lstsq(H, v, rcond=None)[0]
    off = float(np.max(np.abs(H @ xd - v)))
    if not off <= STATE_TOLERANCE:
        raise ClosureError(
            f"v breaks the closures by {off:.3g} (tolerance {STATE_TOLERANCE:g}): it is not H(x) x_dot for any x_dot",
            residual=off, tolerance=STATE_TOLERANCE,
        )
    return x, xd


def _leg_jacobian(legs) -> np.ndarray:
    """dy/dx, shape (9, 3) (or (B, 9, 3)), from the kernel's legs: rows h_theta, h_alpha, then I."""
    rows = [legs[i][2] for i in range(3)] + [legs[i][3] for i in range(3)]
    Y = np.array(rows, dtype=float)
    if Y.ndim == 3:  # batched: (6, 3, B) -> (B, 6, 3)
        Y = np.moveaxis(Y, -1, 0)
        return np.concatenate([Y, np.broadcast_to(np.eye(3), (len(Y), 3, 3))], axis=1)
    return np.vstack([Y, np.eye(3)])


def velocity_map(mech: Mechanism, pose, mode: WorkingMode = PAPER_MODE) -> np.ndarray:
    """H = dq/dx, shape (nv, 3): the tree velocity v = H x_dot of a platform rate x_dot."""
    kc = terms.ReducedConstants.from_parameters(mech.params, mode)
    x = tuple(float(c) for c in np.asarray(pose, dtype=float))
    try:
        legs = terms.evaluate(kc, x, (0.0, 0.0, 0.0), terms.SCALAR)[2]
    except terms.OutOfReach as failure:
        raise _leg_failure(failure, x, 0.0) from None
    return tree_map(mech) @ _leg_jacobian(legs)


def _closed_form_evaluator(kc: terms.ReducedConstants, torques):
    """x_ddot(t, x, x_dot) -> (x_ddot, tau, legs), floats, by the closed-form kernel (legs: the kernel's).

    ``torques(t, legs, x, xd)`` gives tau. Names are bound locally: this runs
    once per stage of every step.
    """
    kernel, solve, SCALAR = terms.evaluate, terms.solve_symmetric, terms.SCALAR
    lean = getattr(torques, "lean", None)

    def f(t, x, xd):
        m, b, legs, _ = kernel(kc, x, xd, SCALAR)
        L1, L2, L3 = legs
        if lean is not None:  # the common case, called directly: this runs 1 to 4 times a step
            t1, t2, t3 = tau = lean(t, (L1[0], L2[0], L3[0]), (L1[4], L2[4], L3[4]))
        else:
            t1, t2, t3 = tau = torques(t, legs, x, xd)
        h1, h2, h3 = L1[2], L2[2], L3[2]
        rhs = (
            t1 * h1[0] + t2 * h2[0] + t3 * h3[0] - b[0],
            t1 * h1[1] + t2 * h2[1] + t3 * h3[1] - b[1],
            t1 * h1[2] + t2 * h2[2] + t3 * h3[2] - b[2],
        )
        return solve(m, rhs), tau, legs

    return f


def _leg_vectors(legs, x, xd):
    """y, y_dot and y_ddot0 (at x_ddot = 0), each (9,), from the kernel's legs."""
    y = np.array([legs[0][0], legs[1][0], legs[2][0], legs[0][1], legs[1][1], legs[2][1], *x])
    yd = np.array([legs[0][4], legs[1][4], legs[2][4], legs[0][5], legs[1][5], legs[2][5], *xd])
    ydd0 = np.array([legs[0][6], legs[1][6], legs[2][6], legs[0][7], legs[1][7], legs[2][7], 0.0, 0.0, 0.0])
    return y, yd, ydd0


def _pinocchio_evaluator(mech: Mechanism, kc: terms.ReducedConstants, torques):
    """x_ddot(t, x, x_dot) -> (x_ddot, tau, legs) by crba and rnea of the tree: the formulation term by term."""
    model, data, T, act = mech.model, mech.create_data(), tree_map(mech), mech.actuated_v

    def f(t, x, xd):
        legs = terms.evaluate(kc, x, xd, terms.SCALAR)[2]  # only the kinematics: q(x), H, a0
        tau = torques(t, legs, x, xd)
        y, yd, ydd0 = _leg_vectors(legs, x, xd)
        q, v, a0 = T @ y, T @ yd, T @ ydd0
        H = T @ _leg_jacobian(legs)
        M = pin.crba(model, data, q)
        rhs = H[act].T @ np.asarray(tau) - H.T @ pin.rnea(model, data, q, v, a0)
        return tuple(np.linalg.solve(H.T @ M @ H, rhs).tolist()), tau, legs

    return f


def _torque_source(mech: Mechanism, law: TorqueLaw):
    """torques(t, legs, x, xd) -> 3 floats, through the law's lean ``actuators`` method when it has one."""
    lean = getattr(law, "actuators", None)
    if lean is not None:
        def torques(t, legs, x, xd):
            return lean(t, (legs[0][0], legs[1][0], legs[2][0]), (legs[0][4], legs[1][4], legs[2][4]))
        torques.lean = lean  # lets the closed-form evaluator call it without this wrapper
        return torques
    T = tree_map(mech)

    def torques(t, legs, x, xd):
        y, yd, _ = _leg_vectors(legs, x, xd)
        return tuple(float(f) for f in law(t, T @ y, T @ yd))

    return torques


def leg_closure_residual(mech: Mechanism, pose: np.ndarray, theta: np.ndarray, alpha: np.ndarray) -> float:
    """Largest |P_i - (B_i + l1 n_theta + l2 n_alpha)| over the legs and samples (Eq. 10-12) [m].

    The tree's closure residual of a configuration assembled by
    ``tree_vector`` from (theta, alpha, pose) is this residual, computed
    without a Pinocchio call per sample.
    """
    u, w = kinematics.leg_targets(mech.params, np.atleast_2d(pose))
    l1, l2 = kinematics._leg_lengths(mech.params)
    du = u - l1 * np.cos(theta) - l2 * np.cos(alpha)
    dw = w - l1 * np.sin(theta) - l2 * np.sin(alpha)
    return float(np.max(np.hypot(du, dw))) if du.size else 0.0


def simulate_reduced(
    mech: Mechanism,
    x0,
    xd0,
    law: TorqueLaw,
    *,
    dt: float,
    duration: float,
    integrator: str = "rk4",
    route: str = "closed_form",
    mode: WorkingMode = PAPER_MODE,
) -> Simulation:
    """Integrate the reduced dynamics from (x0, x_dot0) under ``law``.

    Args:
        mech: the 2-RRC/1-RRS mechanism.
        x0, xd0: start pose (x_p, z_p, gamma) and rate, shape (3,) each
            (:func:`reduced_state` converts a tree state).
        law: tau = law(t, q, v) [N m], the interface of ``dynamics.simulate``;
            a law with an ``actuators(t, theta, theta_dot)`` method (e.g.
            ``GridTorqueLaw``) is called through it, without building q and v.
        dt, duration: step and length [s].
        integrator: "rk4" or "euler" (semi-implicit, as MuJoCo's default).
        route: "closed_form" or "pinocchio" (module docstring).
        mode: the working mode.

    Returns:
        A ``dynamics.Simulation``; its drifts are the legs' closure residual
        of the stored states, at rounding level by construction.

    Raises:
        ParameterError: on a bad step, duration, integrator or route, or a
            state that turns non-finite.
        UnreachablePoseError, SingularConfigurationError: when the motion
            leaves the workspace or meets a leg singularity (with the time).
    """
    if integrator not in INTEGRATORS:
        raise ParameterError(f"integrator {integrator!r} is not one of {', '.join(INTEGRATORS)}")
    if route not in ROUTES:
        raise ParameterError(f"route {route!r} is not one of {', '.join(ROUTES)}")
    if not (dt > 0 and duration > 0 and np.isfinite(dt) and np.isfinite(duration)):
        raise ParameterError(f"dt and duration must be finite and > 0, got dt={dt!r}, duration={duration!r}")
    x0, xd0 = np.asarray(x0, dtype=float), np.asarray(xd0, dtype=float)
    if x0.shape != (3,) or xd0.shape != (3,) or not (np.all(np.isfinite(x0)) and np.all(np.isfinite(xd0))):
        raise ParameterError(f"x0 and xd0 must be 3 finite numbers each, got {x0!r}, {xd0!r}")
    kc = terms.ReducedConstants.from_parameters(mech.params, mode)
    torques = _torque_source(mech, law)
    f = _closed_form_evaluator(kc, torques) if route == "closed_form" else _pinocchio_evaluator(mech, kc, torques)
    steps = int(round(duration / dt))
    x, xd = tuple(x0.tolist()), tuple(xd0.tolist())
    # One flat list of floats, 21 per stored state (y, y_dot, tau), turned into an array once at the end:
    # cheaper than a list of tuples per quantity.
    record = []
    extend = record.extend
    h, h2, h6 = dt, 0.5 * dt, dt / 6.0
    t = 0.0
    try:
        for k in range(steps + 1):
            t = k * dt
            a1, tau, (L1, L2, L3) = f(t, x, xd)
            extend((L1[0], L2[0], L3[0], L1[1], L2[1], L3[1], *x, L1[4], L2[4], L3[4], L1[5], L2[5], L3[5], *xd, *tau))
            if k == steps:
                break
            if integrator == "euler":
                xd = (xd[0] + h * a1[0], xd[1] + h * a1[1], xd[2] + h * a1[2])
                x = (x[0] + h * xd[0], x[1] + h * xd[1], x[2] + h * xd[2])
                continue
            x2 = (x[0] + h2 * xd[0], x[1] + h2 * xd[1], x[2] + h2 * xd[2])
            v2 = (xd[0] + h2 * a1[0], xd[1] + h2 * a1[1], xd[2] + h2 * a1[2])
            a2 = f(t + h2, x2, v2)[0]
            x3 = (x[0] + h2 * v2[0], x[1] + h2 * v2[1], x[2] + h2 * v2[2])
            v3 = (xd[0] + h2 * a2[0], xd[1] + h2 * a2[1], xd[2] + h2 * a2[2])
            a3 = f(t + h2, x3, v3)[0]
            x4 = (x[0] + h * v3[0], x[1] + h * v3[1], x[2] + h * v3[2])
            v4 = (xd[0] + h * a3[0], xd[1] + h * a3[1], xd[2] + h * a3[2])
            a4 = f(t + h, x4, v4)[0]
            x = tuple(x[i] + h6 * (xd[i] + 2.0 * v2[i] + 2.0 * v3[i] + v4[i]) for i in range(3))
            xd = tuple(xd[i] + h6 * (a1[i] + 2.0 * a2[i] + 2.0 * a3[i] + a4[i]) for i in range(3))
    except terms.OutOfReach as failure:
        raise _leg_failure(failure, np.array(x), t) from None
    table = np.array(record).reshape(steps + 1, 21)
    Y, YD, TAU = table[:, 0:9], table[:, 9:18], table[:, 18:21]
    T = tree_map(mech)
    drift = leg_closure_residual(mech, Y[:, 6:9], Y[:, 0:3], Y[:, 3:6])
    return Simulation(dt * np.arange(steps + 1), Y @ T.T, YD @ T.T, np.ascontiguousarray(TAU), drift, drift)


def tree_states(mech: Mechanism, X: np.ndarray, XD: np.ndarray, mode: WorkingMode = PAPER_MODE):
    """Tree states (q, v), each (N, nv), of N reduced states, by the kernel on arrays, and their closure drift.

    The same formulas as the simulation loop, so q and v are those the law
    saw, to rounding.

    Returns:
        (q, v, drift): drift is :func:`leg_closure_residual` of the states [m].
    """
    kc = terms.ReducedConstants.from_parameters(mech.params, mode)
    legs = terms.evaluate(kc, X.T, XD.T, terms.VECTOR)[2]
    Y = np.stack([legs[i][0] for i in range(3)] + [legs[i][1] for i in range(3)] + list(X.T), axis=1)
    YD = np.stack([legs[i][4] for i in range(3)] + [legs[i][5] for i in range(3)] + list(XD.T), axis=1)
    T = tree_map(mech)
    return Y @ T.T, YD @ T.T, leg_closure_residual(mech, X, Y[:, 0:3], Y[:, 3:6])


__all__ = [
    "INTEGRATORS", "LEG_COORDINATES", "ROUTES", "leg_closure_residual", "reduced_state", "simulate_reduced",
    "tree_map", "tree_states", "velocity_map",
]
