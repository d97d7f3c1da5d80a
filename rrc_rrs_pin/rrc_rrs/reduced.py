"""Reduced-coordinate simulation of the 2-RRC/1-RRS: the platform pose is the state.

The state is x = (x_p, z_p, gamma) [m, m, rad] and its rate x_dot. The closed
form gives the tree configuration q(x), H = dq/dx and the tree acceleration
a0 at x_ddot = 0, so that a = H x_ddot + a0 satisfies the closures exactly
(no drift, no projection). Projecting the tree's equations of motion on H
removes the closure reactions (J_c H = 0):

    (H^T M H) x_ddot = (S H)^T tau - H^T rnea(q, v, a0).

The state x is a set of reduced coordinates of the generic layer
(:class:`PlatformCoordinates`, behind ``closedloop.Coordinates``), and two
routes evaluate the right-hand terms:

- ``route="closed_form"`` (default): H^T M H and H^T rnea from the legs'
  Lagrangian in scalar maths (see ``_reduced_terms``), no Pinocchio call,
  compiled by numba when it is installed (the ``fast`` extra) and pure
  Python otherwise, in a scalar fixed-step loop (RK4 or semi-implicit Euler)
  written for it: it keeps the 2-RRC/1-RRS at about MuJoCo's speed;
- ``route="pinocchio"``: the generic ``closedloop.simulate_reduced`` on
  :class:`PlatformCoordinates`, with ``pin.crba`` and ``pin.rnea`` of the URDF
  tree, the formulation term by term, as the cross-check.

The generic constrained simulator ``dynamics.simulate`` stays the reference:
tests/test_reduced.py checks this one against it.
"""

from __future__ import annotations

import numpy as np

from .. import closedloop
from . import _reduced_terms as terms
from . import kinematics
from .dynamics import Simulation, TorqueLaw
from ..errors import ClosureError, ParameterError, SingularConfigurationError, UnreachablePoseError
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


def _leg_failure(failure: terms.OutOfReach, x, t: float | None) -> Exception:
    leg, margin, sin_knee = failure.args
    where = _pose_text(x) if t is None else f"{_pose_text(x)} at t = {t:.6g} s"
    if np.isfinite(sin_knee):
        return SingularConfigurationError(
            f"leg {leg} is stretched or folded at {where}: |sin(alpha - theta)| = {sin_knee:.3g} "
            f"< {kinematics.LEG_SINGULARITY_TOLERANCE:g}; the simulation cannot continue through a singularity"
        )
    if not np.all(np.isfinite(x)):
        return ParameterError(f"the simulated state became non-finite at {where} (gains too high for dt?)")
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
    """dy/dx, shape (9, 3), from the structured legs of ``terms.evaluate``: rows h_theta, h_alpha, then I."""
    rows = [legs[i][2] for i in range(3)] + [legs[i][3] for i in range(3)]
    return np.vstack([np.array(rows, dtype=float), np.eye(3)])


def velocity_map(mech: Mechanism, pose, mode: WorkingMode = PAPER_MODE) -> np.ndarray:
    """H = dq/dx, shape (nv, 3): the tree velocity v = H x_dot of a platform rate x_dot."""
    kc = terms.ReducedConstants.from_parameters(mech.params, mode)
    x = tuple(float(c) for c in np.asarray(pose, dtype=float))
    try:
        legs = terms.evaluate(kc, x, (0.0, 0.0, 0.0), terms.SCALAR)[2]
    except terms.OutOfReach as failure:
        raise _leg_failure(failure, x, 0.0) from None
    return tree_map(mech) @ _leg_jacobian(legs)


_TH = tuple(terms.leg_offset(i, terms.THETA) for i in range(3))
_AL = tuple(terms.leg_offset(i, terms.ALPHA) for i in range(3))
_TD = tuple(terms.leg_offset(i, terms.THETA_DOT) for i in range(3))
_AD = tuple(terms.leg_offset(i, terms.ALPHA_DOT) for i in range(3))
_TDD = tuple(terms.leg_offset(i, terms.THETA_DDOT0) for i in range(3))
_ADD = tuple(terms.leg_offset(i, terms.ALPHA_DDOT0) for i in range(3))
_HT = tuple(terms.leg_offset(i, terms.H_THETA) for i in range(3))
_HA = tuple(terms.leg_offset(i, terms.H_ALPHA) for i in range(3))


_Y_LEGS = np.array(_TH + _AL)
_YD_LEGS = np.array(_TD + _AD)
_YDD0_LEGS = np.array(_TDD + _ADD)
_DY_LEGS = np.array([[h + j for j in range(3)] for h in _HT + _HA])
"""Where y = (theta, alpha), its rate, its rate at x_ddot = 0 and dy/dx sit in the kernel's flat output."""


def _leg_vectors(o, x, xd):
    """y, y_dot and y_ddot0 (at x_ddot = 0), each (9,), from a flat kernel output ``o``."""
    y = np.array([o[_TH[0]], o[_TH[1]], o[_TH[2]], o[_AL[0]], o[_AL[1]], o[_AL[2]], *x])
    yd = np.array([o[_TD[0]], o[_TD[1]], o[_TD[2]], o[_AD[0]], o[_AD[1]], o[_AD[2]], *xd])
    ydd0 = np.array([o[_TDD[0]], o[_TDD[1]], o[_TDD[2]], o[_ADD[0]], o[_ADD[1]], o[_ADD[2]], 0.0, 0.0, 0.0])
    return y, yd, ydd0


def _torque_source(mech: Mechanism, law: TorqueLaw):
    """torques(t, o, x, xd) -> 3 floats from a flat kernel output; ``.lean`` is the law's own fast method, if any."""
    lean = getattr(law, "actuators", None)
    T = tree_map(mech)

    def torques(t, o, x, xd):
        if lean is not None:
            return lean(t, (o[_TH[0]], o[_TH[1]], o[_TH[2]]), (o[_TD[0]], o[_TD[1]], o[_TD[2]]))
        y, yd, _ = _leg_vectors(o, x, xd)
        return tuple(float(f) for f in law(t, T @ y, T @ yd))

    torques.lean = lean
    return torques


def _closed_form_evaluator(kc: terms.ReducedConstants, torques, compiled: bool):
    """x_ddot(t, x, x_dot) -> (x_ddot, tau, o): floats, by the closed-form kernel (o: its flat output).

    Names are bound locally and the law's lean method is called directly:
    this runs once per stage of every step.
    """
    kernel, legs_of = terms.scalar_kernel(compiled)
    legs = legs_of(kc)
    b4, m0, Jx, weight = kc.b4, kc.m0, kc.Jx, kc.weight
    solve, tolerance, lean = terms.solve_symmetric, kinematics.LEG_SINGULARITY_TOLERANCE, torques.lean
    REACH, KNEE, M, B = terms.OUT_REACH, terms.OUT_SIN_KNEE, terms.OUT_M, terms.OUT_B
    (t1_, t2_, t3_), (d1_, d2_, d3_), (h1, h2, h3) = _TH, _TD, _HT

    def f(t, x, xd):
        try:
            o = kernel(legs, b4, m0, Jx, weight, x[0], x[1], x[2], xd[0], xd[1], xd[2])
        except ZeroDivisionError:  # pure Python only: a leg exactly stretched, or out of reach
            raise terms.diagnose(kc, x, xd) from None
        if not (o[REACH] > 0.0 and o[KNEE] >= tolerance):
            raise terms.diagnose(kc, x, xd)
        if lean is not None:
            t1, t2, t3 = tau = lean(t, (o[t1_], o[t2_], o[t3_]), (o[d1_], o[d2_], o[d3_]))
        else:
            t1, t2, t3 = tau = torques(t, o, x, xd)
        rhs = (
            t1 * o[h1] + t2 * o[h2] + t3 * o[h3] - o[B],
            t1 * o[h1 + 1] + t2 * o[h2 + 1] + t3 * o[h3 + 1] - o[B + 1],
            t1 * o[h1 + 2] + t2 * o[h2 + 2] + t3 * o[h3 + 2] - o[B + 2],
        )
        return solve(o[M:M + 6], rhs), tau, o

    return f


class PlatformCoordinates(closedloop.Coordinates):
    """The platform pose x = (x_p, z_p, gamma) [m, m, rad] as reduced coordinates of the 2-RRC/1-RRS, in closed form.

    q(x), H and a0 come from the closed-form kernel (``_reduced_terms``),
    with no iteration, so the coordinates need no data. The generic
    simulators (``closedloop.simulate_reduced``, ``closedloop.rollout``) take
    them as they take any coordinates; :func:`simulate_reduced` below runs
    the same equation with the kernel's own H^T M H and H^T rnea instead of
    Pinocchio's (``route="closed_form"``).
    """

    names = ("x_p", "z_p", "gamma")
    size = 3

    def __init__(self, mech: Mechanism, mode: WorkingMode = PAPER_MODE):
        self.mech, self.mode = mech, mode
        self._kc = terms.ReducedConstants.from_parameters(mech.params, mode)
        self._T = tree_map(mech)
        self._kernel, legs_of = terms.scalar_kernel(True)
        self._legs = legs_of(self._kc)

    def point(self, data, x, x_dot) -> closedloop.Point:
        kc = self._kc
        x, xd = tuple(float(c) for c in x), tuple(float(c) for c in x_dot)
        try:
            o = self._kernel(self._legs, kc.b4, kc.m0, kc.Jx, kc.weight, *x, *xd)
        except ZeroDivisionError:  # pure Python only: a leg exactly stretched, or out of reach
            raise _leg_failure(terms.diagnose(kc, x, xd), x, None) from None
        if not (o[terms.OUT_REACH] > 0.0 and o[terms.OUT_SIN_KNEE] >= kinematics.LEG_SINGULARITY_TOLERANCE):
            raise _leg_failure(terms.diagnose(kc, x, xd), x, None)
        o = np.asarray(o)
        y, yd, ydd0 = np.empty(9), np.empty(9), np.zeros(9)
        y[:6], y[6:], yd[:6], yd[6:], ydd0[:6] = o[_Y_LEGS], x, o[_YD_LEGS], xd, o[_YDD0_LEGS]
        dy = np.empty((9, 3))
        dy[:6], dy[6:] = o[_DY_LEGS], np.eye(3)
        T = self._T
        return closedloop.Point(T @ y, T @ yd, T @ dy, T @ ydd0)

    def check_start(self, data, x) -> None:
        """SingularConfigurationError at a direct-kinematics or leg singularity (``kinematics.pose_jacobian``'s checks)."""
        self.check_starts(self.mech.params, np.asarray(x, dtype=float)[None], self.mode)

    @staticmethod
    def check_starts(params, poses: np.ndarray, mode: WorkingMode) -> None:
        """The check of :meth:`check_start` on poses (B, 3) with parameters ``params``, in one call."""
        try:
            kinematics.pose_jacobian(params, poses, mode)
        except SingularConfigurationError as error:
            raise SingularConfigurationError(f"the start is refused: {error}") from None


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


def _check_options(integrator: str, route: str, dt: float, duration: float) -> int:
    """The step count; ParameterError unless the integrator and route are known and dt, duration finite and > 0."""
    if integrator not in INTEGRATORS:
        raise ParameterError(f"integrator {integrator!r} is not one of {', '.join(INTEGRATORS)}")
    if route not in ROUTES:
        raise ParameterError(f"route {route!r} is not one of {', '.join(ROUTES)}")
    return closedloop.check_simulation_options("rk4", dt, duration)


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
    compiled: bool = True,
    max_values: int = closedloop.MAX_VALUES,
) -> Simulation:
    """Integrate the reduced dynamics from (x0, x_dot0) under ``law``.

    The generic ``closedloop.simulate_reduced`` on :class:`PlatformCoordinates`,
    with the closed-form kernel's own terms and a scalar fixed-step loop on
    the default route (six times fewer calls than the generic loop's arrays).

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
        compiled: run the closed-form kernel compiled by numba when numba is
            installed (the ``fast`` extra); False: the pure-Python kernel.
        max_values: the most floats the result may hold (``closedloop.MAX_VALUES``).

    Returns:
        A ``dynamics.Simulation``; its drifts are the legs' closure residual
        of the stored states, at rounding level by construction.

    Raises:
        ParameterError: on a bad step, duration, integrator, route or work
            size, or a state that turns non-finite.
        SingularConfigurationError: when the start is at a direct singularity.
        UnreachablePoseError, SingularConfigurationError: when the motion
            leaves the workspace or meets a leg singularity (with the time);
            on the Pinocchio route, the generic simulator's SimulationError
            wrapping them.
    """
    steps = _check_options(integrator, route, dt, duration)
    x0, xd0 = np.asarray(x0, dtype=float), np.asarray(xd0, dtype=float)
    if x0.shape != (3,) or xd0.shape != (3,) or not (np.all(np.isfinite(x0)) and np.all(np.isfinite(xd0))):
        raise ParameterError(f"x0 and xd0 must be 3 finite numbers each, got {x0!r}, {xd0!r}")
    closedloop.check_work_size(steps + 1, 1, 21, max_values)  # y, y_dot, tau per stored state
    coordinates = PlatformCoordinates(mech, mode)
    coordinates.check_start(None, x0)
    if route == "pinocchio":
        generic = {"rk4": "rk4", "euler": "semi_implicit_euler"}[integrator]
        return closedloop.simulate_reduced(coordinates, x0, xd0, law, dt=dt, duration=duration, integrator=generic, max_values=max_values)
    kc = terms.ReducedConstants.from_parameters(mech.params, mode)
    f = _closed_form_evaluator(kc, _torque_source(mech, law), compiled)
    x, xd = tuple(x0.tolist()), tuple(xd0.tolist())
    # One flat list of floats, 21 per stored state (y, y_dot, tau), turned into an array once at the end:
    # cheaper than a list of tuples per quantity.
    record = []
    extend = record.extend
    (th1, th2, th3), (al1, al2, al3), (td1, td2, td3), (ad1, ad2, ad3) = _TH, _AL, _TD, _AD
    h, h2, h6 = dt, 0.5 * dt, dt / 6.0
    t = 0.0
    try:
        for k in range(steps + 1):
            t = k * dt
            a1, tau, o = f(t, x, xd)
            extend((o[th1], o[th2], o[th3], o[al1], o[al2], o[al3], *x, o[td1], o[td2], o[td3], o[ad1], o[ad2], o[ad3], *xd, *tau))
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
