"""Batched rollouts: B reduced-coordinate simulations of the 2-RRC/1-RRS at once.

The B runs may differ in start states, gains, torque tables (through the law)
and parameters. Every step is vectorised over B: the closed-form kinematics
and reduced dynamics of ``_reduced_terms`` run on arrays (B,), the same
formulas as the single-trajectory loop of ``reduced``, so a batch reproduces
B single runs to rounding.

``route="pinocchio"`` takes the tree terms from Pinocchio's batched C++
calls instead, through two ``pin.ModelPool`` built once per rollout: the
bias H^T rnea(q, v, a0) in one ``rneaInParallel`` of B columns, and
H^T M H from ``rneaInParallel`` on a gravity-free copy of the model with
zero velocity (rnea(q, 0, H e_j) = M H e_j), 3B columns in one call.

A run that leaves the workspace, meets a leg singularity or turns
non-finite is stopped there: ``Rollout.failed_at`` records the time of its
first bad state, and its samples from that time on are NaN. The others go on.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from . import _reduced_terms as terms
from . import kinematics
from .dynamics import default_threads
from ..errors import ParameterError
from .model import Mechanism
from .parameters import Parameters
from .. import closedloop
from .reduced import PlatformCoordinates, _check_options, tree_map
from .working_modes import PAPER_MODE, WorkingMode


class Rollout(closedloop.ReducedRollout):
    """B simulated motions on one time grid: a ``closedloop.ReducedRollout`` whose x is the platform pose.

    Attributes:
        t: times, shape (N,) [s].
        x, x_dot: platform pose and rate, shape (B, N, 3) (also as ``pose``, ``pose_dot``).
        theta, theta_dot: actuator angles and rates, shape (B, N, na) [rad, rad/s].
        tau: the torques applied over each step (at its start), shape (B, N, na) [N m].
        failed_at: time [s] at which each run stopped (workspace left,
            singularity or non-finite state), NaN for runs that completed, shape (B,).
    """

    @property
    def pose(self) -> np.ndarray:
        """x_p, z_p, gamma [m, m, rad], shape (B, N, 3)."""
        return self.x

    @property
    def pose_dot(self) -> np.ndarray:
        """The platform's rate, shape (B, N, 3)."""
        return self.x_dot


def _as_batch(name: str, value) -> np.ndarray:
    value = np.asarray(value, dtype=float)
    if value.ndim != 2 or value.shape[1] != 3 or not np.all(np.isfinite(value)):
        raise ParameterError(f"{name} must be finite with shape (B, 3), got shape {value.shape}")
    return value


class _PinocchioTerms:
    """H^T M H and H^T rnea(q, v, a0) of B states by the generic layer's ``ReducedTerms`` (rneaInParallel, pools built once)."""

    def __init__(self, mech: Mechanism, batch: int, threads: int):
        self.T = tree_map(mech)
        self.terms = closedloop.ReducedTerms(mech, 3, batch, threads)

    def __call__(self, legs, x, xd):
        """(Mx, b) as the kernel returns them, from the legs' kinematics."""
        T = self.T
        Y = np.stack([legs[i][0] for i in range(3)] + [legs[i][1] for i in range(3)] + list(x))
        YD = np.stack([legs[i][4] for i in range(3)] + [legs[i][5] for i in range(3)] + list(xd))
        YDD0 = np.stack([legs[i][6] for i in range(3)] + [legs[i][7] for i in range(3)] + [np.zeros_like(x[0])] * 3)
        B = Y.shape[1]
        dY = np.zeros((9, 3, B))  # dy/dx: rows h_theta, h_alpha, then the identity
        for i in range(3):
            for j in range(3):
                dY[i, j] = legs[i][2][j]
                dY[3 + i, j] = legs[i][3][j]
        dY[6:9] = np.eye(3)[:, :, None]
        H = np.einsum("qy,yjb->bqj", T, dY)  # (B, nv, 3)
        Mx, b = self.terms((T @ Y).T, (T @ YD).T, (T @ YDD0).T, H)
        return (Mx[:, 0, 0], Mx[:, 0, 1], Mx[:, 0, 2], Mx[:, 1, 1], Mx[:, 1, 2], Mx[:, 2, 2]), (b[:, 0], b[:, 1], b[:, 2])


VALUES_PER_STATE = 15
"""Floats a rollout stores per run and state: pose, pose rate, theta, theta rate and tau, three each."""


def rollout(
    mech: Mechanism,
    x0,
    xd0,
    law,
    *,
    dt: float,
    duration: float,
    integrator: str = "euler",
    route: str = "closed_form",
    mode: WorkingMode = PAPER_MODE,
    params: Sequence[Parameters] | None = None,
    threads: int | None = None,
    max_values: int = closedloop.MAX_VALUES,
) -> Rollout:
    """Simulate B reduced-coordinate runs at once.

    Args:
        mech: the mechanism (its parameters serve every run unless ``params`` is given).
        x0, xd0: start poses and rates, shape (B, 3) each.
        law: a batched law with ``actuators(t, theta, theta_dot) -> tau``,
            all (na, B) arrays, e.g. ``grid_law.BatchedGridLaw``.
        dt, duration: step and length [s].
        integrator: "euler" (semi-implicit, MuJoCo's default) or "rk4".
        route: "closed_form" or "pinocchio" (module docstring).
        mode: the working mode of every run.
        params: B parameter sets, one per run (closed-form route only).
        threads: threads of the Pinocchio route's batched calls (default: all cores).
        max_values: the most floats the result may hold (``closedloop.MAX_VALUES``).

    Returns:
        A :class:`Rollout`.

    Raises:
        ParameterError: on bad shapes, step, duration, integrator, route or work size.
        SingularConfigurationError: when a start is at a direct singularity (or a leg's).
    """
    steps = _check_options(integrator, route, dt, duration)
    x0, xd0 = _as_batch("x0", x0), _as_batch("xd0", xd0)
    B = len(x0)
    closedloop.check_work_size(steps + 1, B, VALUES_PER_STATE, max_values)
    if xd0.shape != x0.shape:
        raise ParameterError(f"x0 and xd0 must have the same shape (B, 3), got {x0.shape} and {xd0.shape}")
    if getattr(law, "batch", B) not in (1, B):
        raise ParameterError(f"the law holds {law.batch} runs, the start states {B}")
    if params is None:
        kc = terms.ReducedConstants.from_parameters(mech.params, mode)
    else:
        if route != "closed_form":
            raise ParameterError("per-run parameters need route='closed_form' (the Pinocchio route has one model)")
        if len(params) != B:
            raise ParameterError(f"params must hold one Parameters per run ({B}), got {len(params)}")
        kc = terms.ReducedConstants.stack([terms.ReducedConstants.from_parameters(p, mode) for p in params])
    runs_of = {}  # the start poses of each distinct parameter set, checked at once
    for b, p in enumerate([mech.params] * B if params is None else params):
        runs_of.setdefault(p, []).append(b)
    for p, runs in runs_of.items():
        PlatformCoordinates.check_starts(p, x0[runs], mode)
    tree_terms = _PinocchioTerms(mech, B, threads or default_threads()) if route == "pinocchio" else None
    torques = law.actuators

    def f(t, x, xd):
        m, b, legs, (reach, sin_knee) = terms.evaluate(kc, x, xd, terms.VECTOR)
        theta = np.stack([legs[0][0], legs[1][0], legs[2][0]])
        theta_dot = np.stack([legs[0][4], legs[1][4], legs[2][4]])
        tau = torques(t, theta, theta_dot)
        if tree_terms is not None:
            m, b = tree_terms(legs, x, xd)
        # (S H)^T tau: component i is sum over legs of h_theta[i] tau; some entries are scalar zeros.
        rhs = np.stack([sum(legs[l][2][i] * tau[l] for l in range(3)) - b[i] for i in range(3)])
        xdd = np.stack(terms.solve_symmetric(m, rhs))
        ok = (reach > 0.0) & (sin_knee >= kinematics.LEG_SINGULARITY_TOLERANCE) & np.all(np.isfinite(xdd), axis=0)
        return xdd, tau, theta, theta_dot, ok

    N = steps + 1
    out = {name: np.full((N, 3, B), np.nan) for name in ("x", "x_dot", "theta", "theta_dot", "tau")}
    failed_at = np.full(B, np.nan)
    alive = np.ones(B, dtype=bool)
    x, xd = np.ascontiguousarray(x0.T), np.ascontiguousarray(xd0.T)  # (3, B)
    def rate(t, y):
        x, xd = y.reshape(6, B)[:3], y.reshape(6, B)[3:]
        return np.concatenate([xd, f(t, x, xd)[0]]).ravel()

    with np.errstate(all="ignore"):  # failed runs make inf/NaN on the way; they are masked below
        for k in range(N):
            t = k * dt
            a1, tau, theta, theta_dot, ok = f(t, x, xd)
            if not np.all(ok[alive]):
                newly = alive & ~ok
                failed_at[newly] = t
                alive &= ok
            for name, value in (("x", x), ("x_dot", xd), ("theta", theta), ("theta_dot", theta_dot), ("tau", tau)):
                out[name][k][:, alive] = value[:, alive]
            if k == steps or not alive.any():
                break
            if integrator == "euler":
                xd = xd + dt * a1
                x = x + dt * xd
            else:  # the state (x, x_dot) of the B runs as one vector for the generic Runge-Kutta step
                y = closedloop.rk_step(closedloop.RK4, rate, t, np.concatenate([x, xd]).ravel(), dt,
                                       first_rate=np.concatenate([xd, a1]).ravel()).y.reshape(6, B)
                x, xd = y[:3].copy(), y[3:].copy()
            # A failed run's state is frozen at its last good value, so that it cannot poison the batch.
            x[:, ~alive], xd[:, ~alive] = x0.T[:, ~alive], 0.0
    fields = {name: np.ascontiguousarray(value.transpose(2, 0, 1)) for name, value in out.items()}
    return Rollout(t=dt * np.arange(N), failed_at=failed_at, **fields)


__all__ = ["Rollout", "rollout"]
