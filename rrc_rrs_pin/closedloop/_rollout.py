"""Batched rollouts: B reduced-coordinate simulations of any mechanism at once.

The B runs share the coordinates and differ in start states and, through
the law, in gains or torque tables. Each stage evaluates the coordinates run
by run (each run has its own data: warm start and scratch), then stacks the
dynamics: H^T M H and H^T rnea(q, v, a0) of all runs in two
``rneaInParallel`` calls (``_reduced.ReducedTerms``), and one stacked solve.
The state of the B runs is one vector for ``rk_step``, so a batch steps
exactly as B single runs of ``simulate_reduced`` do, to rounding.

A run that fails (its assembly, a direct singularity, a non-finite state)
is stopped there: ``ReducedRollout.failed_at`` records the time of its first
bad state, and its samples from that time on are NaN. The others go on.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ._errors import ClosedLoopError, ParameterError
from ._integrators import rk_step
from . import _compiled
from ._reduced import MAX_VALUES, METHODS, ReducedTerms, check_simulation_options, check_start, check_work_size, compiled_route, compiled_starts_are_regular


@dataclasses.dataclass(frozen=True)
class ReducedRollout:
    """B simulated motions on one time grid.

    Attributes:
        t: times, shape (N,) [s].
        x, x_dot: the reduced state, shape (B, N, n) each.
        theta, theta_dot: actuator positions and rates, shape (B, N, na).
        tau: the torques applied over each step (at its start), shape (B, N, na).
        failed_at: time [s] of each run's first bad state, NaN for runs that completed, shape (B,).
    """

    t: np.ndarray
    x: np.ndarray
    x_dot: np.ndarray
    theta: np.ndarray
    theta_dot: np.ndarray
    tau: np.ndarray
    failed_at: np.ndarray

    @property
    def completed(self) -> np.ndarray:
        """Which runs reached the end, shape (B,) bool."""
        return np.isnan(self.failed_at)


def _as_batch(coordinates, name: str, value) -> np.ndarray:
    value = np.asarray(value, dtype=float)
    if value.ndim != 2 or value.shape[1] != coordinates.size or not np.all(np.isfinite(value)):
        raise ParameterError(f"{name} must be finite with shape (B, {coordinates.size}), got shape {value.shape}")
    return value


def rollout(
    coordinates,
    x0,
    x_dot0,
    law,
    *,
    dt: float,
    duration: float,
    integrator: str = "rk4",
    threads: int = 1,
    max_values: int = MAX_VALUES,
    compiled: bool | None = None,
) -> ReducedRollout:
    """Simulate B reduced-coordinate runs at once (module docstring).

    Args:
        coordinates: the reduced coordinates, e.g. ``closedloop.ActuatedCoordinates(mech, q)``.
        x0, x_dot0: start states, shape (B, n) each.
        law: a batched law with ``actuators(t, theta, theta_dot) -> tau``, all
            (na, B) arrays, e.g. ``closedloop.FeedForwardPD`` with B gain pairs.
        dt, duration: the step and the simulated time [s].
        integrator: "rk4", "rk3", "midpoint", "heun2", "explicit_euler", "dopri5" (all fixed step dt)
            or "semi_implicit_euler".
        threads: threads of the batched Pinocchio calls (the Python route).
        max_values: the most floats the result may hold.
        compiled: as in ``simulate_reduced``: None takes the compiled kernel
            where it applies (run by run, on one thread), False never, True
            always. Runs the kernel stops are rerun by the Python route, so
            they fail, or recover, as there.

    Raises:
        ParameterError: on bad shapes, integrator, step, duration or work size.
        SingularConfigurationError: when a start is at a direct singularity.
    """
    steps = check_simulation_options(integrator, dt, duration)
    x0, x_dot0 = _as_batch(coordinates, "x0", x0), _as_batch(coordinates, "x_dot0", x_dot0)
    B, n = x0.shape
    if x_dot0.shape != x0.shape:
        raise ParameterError(f"x0 and x_dot0 must have the same shape (B, {n}), got {x0.shape} and {x_dot0.shape}")
    if not callable(getattr(law, "actuators", None)):
        raise ParameterError(
            f"rollout's law must be batched, with actuators(t, theta, theta_dot) -> tau (B, na), such as "
            f"closedloop.FeedForwardPD; got {type(law).__name__}"
        )
    if getattr(law, "batch", B) not in (1, B):
        raise ParameterError(f"the law holds {law.batch} runs, the start states {B}")
    if not (isinstance(threads, int) and threads >= 1):
        raise ParameterError(f"threads must be an integer >= 1, got {threads!r}")
    mech = coordinates.mech
    model, na = mech.model, len(mech.actuated)
    check_work_size(steps + 1, B, 2 * n + 3 * na, max_values)
    if compiled_route(coordinates, law, compiled):
        return _compiled_rollout(coordinates, x0, x_dot0, law, dt=dt, steps=steps, integrator=integrator, threads=threads)
    datas = [coordinates.create_data() for _ in range(B)]
    terms = ReducedTerms(mech, n, B, threads)
    Q, V, A0, H = np.zeros((B, model.nq)), np.zeros((B, model.nv)), np.zeros((B, model.nv)), np.zeros((B, model.nv, n))
    alive = np.ones(B, dtype=bool)
    failed_at = np.full(B, np.nan)

    def evaluate(t, x, x_dot):
        """(x_ddot, tau, theta, theta_dot) of the B runs, (B, n) and (B, na); runs that fail here are marked."""
        for b in np.flatnonzero(alive):
            try:
                p = coordinates.point(datas[b], x[b], x_dot[b])
            except ClosedLoopError:
                alive[b], failed_at[b] = False, t
                continue
            Q[b], V[b], A0[b], H[b] = p.q, p.v, p.a0, p.H
        SH = np.asarray(coordinates.actuation(H))  # (B, na, n)
        theta, theta_dot = Q[:, mech.actuated_q], np.einsum("bai,bi->ba", SH, x_dot)
        tau = np.asarray(law.actuators(t, theta.T, theta_dot.T), dtype=float).T  # (B, na)
        Mx, bias = terms(Q, V, A0, H)
        x_ddot = np.linalg.solve(Mx, (np.einsum("bai,ba->bi", SH, tau) - bias)[..., None])[..., 0]
        bad = alive & ~np.all(np.isfinite(x_ddot), axis=1)
        alive[bad], failed_at[bad] = False, t
        x_ddot[~alive] = 0.0  # a stopped run stays where it stopped and cannot poison the batch
        return x_ddot, tau, theta, theta_dot, Mx

    def rate(t, y):
        y = y.reshape(B, 2 * n)
        return np.concatenate([y[:, n:] * alive[:, None], evaluate(t, y[:, :n], y[:, n:])[0]], axis=1).ravel()

    out = {name: np.full((steps + 1, B, size), np.nan) for name, size in (("x", n), ("x_dot", n), ("theta", na), ("theta_dot", na), ("tau", na))}
    tableau = METHODS[integrator]
    y = np.concatenate([x0, x_dot0], axis=1)
    with np.errstate(all="ignore"):  # failed runs may make inf/NaN on the way; they are masked
        for k in range(steps + 1):
            t = k * dt
            x_ddot, tau, theta, theta_dot, Mx = evaluate(t, y[:, :n], y[:, n:])
            if k == 0:
                if not alive.all():
                    b = int(np.argmin(alive))
                    coordinates.point(datas[b], y[b, :n], y[b, n:])  # raises the failure at the start itself
                for b in range(B):
                    coordinates.check_start(datas[b], y[b, :n])
                    check_start(coordinates, Mx[b], y[b, :n])
            for name, value in (("x", y[:, :n]), ("x_dot", y[:, n:]), ("theta", theta), ("theta_dot", theta_dot), ("tau", tau)):
                out[name][k][alive] = value[alive]
            if k == steps or not alive.any():
                break
            if tableau is None:  # semi-implicit Euler (see _reduced)
                x_dot = y[:, n:] + dt * x_ddot
                y = np.concatenate([y[:, :n] + dt * x_dot * alive[:, None], x_dot], axis=1)
            else:
                first = np.concatenate([y[:, n:] * alive[:, None], x_ddot], axis=1).ravel()
                y_next = rk_step(tableau, rate, t, y.ravel(), dt, first_rate=first).y.reshape(B, 2 * n)
                y = np.where(alive[:, None], y_next, y)
            bad = alive & ~np.all(np.isfinite(y), axis=1)
            alive[bad], failed_at[bad] = False, t + dt
    fields = {name: np.ascontiguousarray(value.transpose(1, 0, 2)) for name, value in out.items()}
    return ReducedRollout(t=dt * np.arange(steps + 1), failed_at=failed_at, **fields)


def _compiled_rollout(coordinates, x0, x_dot0, law, *, dt, steps, integrator, threads) -> ReducedRollout:
    """The B runs by the compiled kernel; the runs it stopped (or whose start it cannot vouch for) again by Python."""
    runs = _compiled.run_batch(coordinates, law, x0, x_dot0, METHODS[integrator], dt, steps)
    redo = np.flatnonzero((runs.status != _compiled.OK) | ~compiled_starts_are_regular(runs)).tolist()
    fields = {"x": runs.x, "x_dot": runs.x_dot, "theta": runs.x.copy(), "theta_dot": runs.x_dot.copy(), "tau": runs.tau}
    failed_at = np.full(len(x0), np.nan)
    if redo:
        again = rollout(coordinates, x0[redo], x_dot0[redo], law.select(redo), dt=dt, duration=steps * dt,
                        integrator=integrator, threads=threads, compiled=False)  # fmt: skip
        for name in fields:
            fields[name][redo] = getattr(again, name)
        failed_at[redo] = again.failed_at
    return ReducedRollout(t=dt * np.arange(steps + 1), failed_at=failed_at, **fields)


__all__ = ["ReducedRollout", "rollout"]
