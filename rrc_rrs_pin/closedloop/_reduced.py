"""Reduced-coordinate simulation of any mechanism: the state is (x, x_dot) of a set of coordinates.

With q(x), H = dq/dx and a0 from the coordinates (see _coordinates), the
tree acceleration a = H x_ddot + a0 meets the closures exactly, and
projecting the tree's equations of motion on H removes the closure
reactions (J H = 0):

    (H^T M H) x_ddot = (S H)^T tau - H^T rnea(q, v, a0).

A single run takes M from ``pin.crba`` and the bias from ``pin.rnea``; a
batched rollout (_rollout) takes both from Pinocchio's ``rneaInParallel``
over the stacked runs (:class:`ReducedTerms`), the same maths to rounding.

Integrators: every explicit Runge-Kutta method steps through
``_integrators.rk_step`` over its tableau (``"rk4"``, ``"rk3"``, ``"midpoint"``, ``"heun2"``,
``"explicit_euler"``, ``"dopri5"``), on the
state y = (x, x_dot). Semi-implicit Euler (``"semi_implicit_euler"``,
MuJoCo's default: x_dot += h x_ddot, then x += h x_dot) is a named special
case: its position update uses the new velocity, a partitioned method that
no single explicit tableau over (x, x_dot) expresses.

Before anything is allocated, the stored arrays' size is checked against
``max_values``; the start is checked against a singularity of the
coordinates (``check_start``), where x cannot describe the motion.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pinocchio as pin

from . import _compiled
from ._batched import DynamicsWorkspace
from ._closures import closure_residual
from ._coordinates import DIRECT_SINGULARITY_TOLERANCE
from ._forward import dense_inertia
from ._errors import ClosedLoopError, ParameterError, SimulationError, SingularConfigurationError
from ._integrators import DOPRI5, EULER, HEUN2, MIDPOINT, RK3, RK4, rk_step
from ._mechanism import Mechanism
from ._simulate import Simulation, TorqueLaw

SEMI_IMPLICIT_EULER = "semi_implicit_euler"

METHODS = {
    "rk4": RK4, "rk3": RK3, "midpoint": MIDPOINT, "heun2": HEUN2, "explicit_euler": EULER, "dopri5": DOPRI5,
    SEMI_IMPLICIT_EULER: None,
}  # fmt: skip
"""The fixed-step methods by name: a tableau for ``rk_step`` (dopri5 propagates its 5th-order solution), or None for semi-implicit Euler."""

INTEGRATORS = tuple(METHODS)

MAX_VALUES = 50_000_000
"""Default cap on the floats a simulation stores (400 MB): a typo in a duration or a batch fails at once [-]."""

INERTIA_CONDITION_LIMIT = 1e12
"""cond(H^T M H) above which a start is refused as singular: x no longer describes the motion there [-]."""


@dataclasses.dataclass(frozen=True)
class ReducedSimulation(Simulation):
    """A simulated motion in reduced coordinates (a ``Simulation`` plus the coordinates).

    Attributes:
        x, x_dot: the reduced state, shape (N, n) each.
    """

    _: dataclasses.KW_ONLY  # after Simulation's defaulted fields
    x: np.ndarray
    x_dot: np.ndarray


def check_simulation_options(integrator: str, dt: float, duration: float) -> int:
    """The step count; ParameterError unless the integrator is known and dt, duration finite and > 0."""
    if integrator not in INTEGRATORS:
        raise ParameterError(f"integrator {integrator!r} is not one of {', '.join(INTEGRATORS)}")
    if not (dt > 0 and duration > 0 and math.isfinite(dt) and math.isfinite(duration)):
        raise ParameterError(f"dt and duration must be finite and > 0, got dt={dt!r}, duration={duration!r}")
    return int(round(duration / dt))


def check_work_size(samples: int, batch: int, width: int, max_values: int) -> None:
    """ParameterError, before any allocation, when samples x batch x width exceeds max_values."""
    total = samples * batch * width
    if total > max_values:
        raise ParameterError(
            f"(steps + 1) x runs x values per state = {samples} x {batch} x {width} = {total:.3g} values exceed the "
            f"work limit of {max_values:.3g}; shorten the duration, enlarge dt, split the batch or pass max_values= to raise it"
        )


def check_start(coordinates, Mx: np.ndarray, x: np.ndarray) -> None:
    """SingularConfigurationError when the reduced inertia at the start is singular (a direct singularity)."""
    condition = float(np.linalg.cond(Mx))
    if not condition <= INERTIA_CONDITION_LIMIT:
        values = ", ".join(f"{n} = {v:.6g}" for n, v in zip(coordinates.names, x))
        raise SingularConfigurationError(
            f"the start ({values}) is at a direct singularity: cond(H^T M H) = {condition:.3g} > {INERTIA_CONDITION_LIMIT:g}; "
            f"start away from it"
        )


class ReducedTerms:
    """H^T M H and H^T rnea(q, v, a0) of B stacked samples by ``rneaInParallel`` (a ``DynamicsWorkspace``, pools built once)."""

    def __init__(self, mech: Mechanism, size: int, batch: int, threads: int = 1):
        """Args:
        mech: the mechanism.
        size: n, the coordinates' count.
        batch: B, the samples per call.
        threads: threads of the batched calls.
        """
        self.threads, self.size, self.batch = threads, size, batch
        self.workspace = DynamicsWorkspace(mech, threads)

    def __call__(self, Q: np.ndarray, V: np.ndarray, A0: np.ndarray, H: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(Mx (B, n, n), b (B, n)) from Q (B, nq), V and A0 (B, nv), H (B, nv, n)."""
        bias = self.workspace.rnea(Q, V, A0)  # (B, nv)
        Mx = np.swapaxes(H, 1, 2) @ self.workspace.mass_times(Q, H)
        Mx = 0.5 * (Mx + np.swapaxes(Mx, 1, 2))
        b = np.einsum("bvi,bv->bi", H, bias)
        return Mx, b


def single_terms(model: pin.Model, data: pin.Data, p) -> tuple[np.ndarray, np.ndarray]:
    """(H^T M H, H^T rnea(q, v, a0)) of one sample by crba and rnea: ``ReducedTerms``' maths, unbatched."""
    return p.H.T @ dense_inertia(model, data, p.q) @ p.H, p.H.T @ pin.rnea(model, data, p.q, p.v, p.a0)


def compiled_route(coordinates, law, compiled: bool | None) -> bool:
    """Whether a run takes the compiled route (``_compiled``): when it applies, unless ``compiled=False``.

    Raises:
        ParameterError: with ``compiled=True`` when it does not apply (the message says why).
    """
    if compiled is False:
        return False
    reason = _compiled.applicable(coordinates, law)
    if reason is not None and compiled:
        raise ParameterError(f"compiled=True, but the compiled route cannot take this run: {reason}")
    return reason is None


def compiled_starts_are_regular(runs: _compiled.CompiledRuns) -> np.ndarray:
    """(B,) bool: whether each compiled run's start passes this module's start checks (else the Python route
    raises its own error); one stacked condition number for the batch (per run, numpy's call costs more than
    a short run's steps)."""
    regular = runs.conditioning0 >= DIRECT_SINGULARITY_TOLERANCE
    with np.errstate(all="ignore"):  # a stopped run's Mx0 may be zeros: its status already sends it to Python
        regular &= np.linalg.cond(runs.Mx0) <= INERTIA_CONDITION_LIMIT
    return regular


def simulate_reduced(
    coordinates,
    x0,
    x_dot0,
    law: TorqueLaw,
    *,
    dt: float,
    duration: float,
    integrator: str = "rk4",
    max_values: int = MAX_VALUES,
    compiled: bool | None = None,
) -> ReducedSimulation:
    """Integrate the reduced dynamics (module docstring) from (x0, x_dot0) under ``law``.

    Args:
        coordinates: the reduced coordinates, e.g. ``closedloop.ActuatedCoordinates(mech, q)``.
        x0, x_dot0: the start, shape (n,) each.
        law: tau = law(t, q, v), shape (na,); a law with an
            ``actuators(t, theta, theta_dot)`` method (``FeedForwardPD``) is
            called through it, with theta = S q and theta_dot = S H x_dot.
        dt, duration: the step and the simulated time [s].
        integrator: "rk4", "rk3", "midpoint", "heun2", "explicit_euler", "dopri5" (all fixed step dt)
            or "semi_implicit_euler".
        max_values: the most floats the result may hold.
        compiled: None (default) runs ``ActuatedCoordinates`` under a
            ``FeedForwardPD`` by the compiled kernel (``_compiled``) and
            anything else by Python; False always by Python; True refuses a
            run the kernel cannot take. A compiled run that meets a state it
            cannot take (see ``_compiled``) is rerun by Python, which recovers
            or raises as below.

    Returns:
        A :class:`ReducedSimulation`; its drifts are the largest closure
        residual (max abs) of the stored configurations [m, rad].

    Raises:
        ParameterError: on a bad integrator, step, duration, start or work size.
        SingularConfigurationError: when the start is at a direct singularity.
        SimulationError: when a step fails (the assembly, a singularity, a
            non-finite state); it carries the time, the cause and ``partial``,
            the motion up to the last good state.
    """
    steps = check_simulation_options(integrator, dt, duration)
    x0, x_dot0 = coordinates.check(x0, "x0"), coordinates.check(x_dot0, "x_dot0")
    mech, n = coordinates.mech, coordinates.size
    model, na = mech.model, len(mech.actuated)
    check_work_size(steps + 1, 1, 2 * n + model.nq + model.nv + na, max_values)
    if compiled_route(coordinates, law, compiled) and law.batch == 1:
        runs = _compiled.run_batch(coordinates, law, x0[None], x_dot0[None], METHODS[integrator], dt, steps)
        if runs.status[0] == _compiled.OK and compiled_starts_are_regular(runs)[0]:
            drift = float(runs.drift[0])
            fields = (dt * np.arange(steps + 1), runs.q[0], runs.v[0], runs.tau[0], drift, drift)
            return ReducedSimulation(*fields, x=runs.x[0], x_dot=runs.x_dot[0])
    data, pdata = coordinates.create_data(), mech.create_data()
    lean = getattr(law, "actuators", None)

    def evaluate(t, x, x_dot):
        p = coordinates.point(data, x, x_dot)
        SH = coordinates.actuation(p.H)
        if lean is not None:
            tau = np.asarray(lean(t, p.q[mech.actuated_q], SH @ x_dot), dtype=float)
        else:
            tau = np.asarray(law(t, p.q, p.v), dtype=float)
        if tau.shape != (na,) or not np.all(np.isfinite(tau)):
            raise ParameterError(f"the torque law returned {tau!r} at t = {t:.6g} s; it must return {na} finite values")
        Mx, b = single_terms(model, pdata, p)
        x_ddot = np.linalg.solve(Mx, SH.T @ tau - b)
        return x_ddot, tau, p, Mx

    def rate(t, y):
        return np.concatenate([y[n:], evaluate(t, y[:n], y[n:])[0]])

    X, XD = np.empty((steps + 1, n)), np.empty((steps + 1, n))
    Q, V, TAU = np.empty((steps + 1, model.nq)), np.empty((steps + 1, model.nv)), np.empty((steps + 1, na))
    tableau = METHODS[integrator]
    y = np.concatenate([x0, x_dot0])
    stored = 0

    def result(k):
        kdata = mech.create_data()
        drift = max((float(np.abs(closure_residual(mech, kdata, q)).max(initial=0.0)) for q in Q[:k]), default=0.0)
        fields = (dt * np.arange(k), Q[:k].copy(), V[:k].copy(), TAU[:k].copy(), drift, drift)
        return ReducedSimulation(*fields, x=X[:k].copy(), x_dot=XD[:k].copy())

    t = 0.0
    try:
        for k in range(steps + 1):
            t = k * dt
            x_ddot, tau, p, Mx = evaluate(t, y[:n], y[n:])
            if k == 0:
                coordinates.check_start(data, y[:n])
                check_start(coordinates, Mx, y[:n])
            X[k], XD[k], Q[k], V[k], TAU[k] = y[:n], y[n:], p.q, p.v, tau
            stored = k + 1
            if k == steps:
                break
            if tableau is None:  # semi-implicit Euler (module docstring)
                x_dot = y[n:] + dt * x_ddot
                y = np.concatenate([y[:n] + dt * x_dot, x_dot])
            else:
                y = rk_step(tableau, rate, t, y, dt, first_rate=np.concatenate([y[n:], x_ddot])).y
            if not np.all(np.isfinite(y)):
                raise ClosedLoopError("the state became non-finite")
    except ClosedLoopError as error:
        if stored == 0:  # the start itself is bad: no motion to return
            raise
        raise SimulationError(
            f"the reduced simulation stopped in the step from t = {t:.6g} s (step {stored} of {steps}): {error}",
            time=t, cause=error, partial=result(stored),
        ) from error
    return result(steps + 1)


__all__ = ["INTEGRATORS", "MAX_VALUES", "ReducedSimulation", "ReducedTerms", "check_simulation_options", "check_work_size", "compiled_route", "simulate_reduced"]
