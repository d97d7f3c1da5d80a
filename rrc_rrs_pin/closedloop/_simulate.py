"""Simulation of a closed-loop mechanism: Runge-Kutta on the tree state, held on the closures.

The state (q, v) is advanced by :func:`._integrators.rk_step`, with q moved
by Pinocchio's ``integrate`` and, on joints whose configuration is a Lie
group with nq != nv (a ``JointModelSpherical``'s quaternion), the stage
rates mapped back to the step's start by the inverse of ``dIntegrate``
(Runge-Kutta-Munthe-Kaas), which keeps each method's order.

Methods (``method=``):
- ``"dopri5"`` (the default): Dormand-Prince 5(4) with error control. A
  step is accepted when every coordinate's local error estimate is within
  ``atol + rtol |y|`` (y: the joint coordinates relative to the neutral
  configuration, and v); otherwise it is redone shorter. The step then
  changes by 0.9 (1/error)^(1/5), at most 5x up and 5x down. States on the
  caller's ``dt`` grid come from the method's continuous extension; the
  internal steps are reported, not stored. The accelerations come from the
  exact KKT solve (``_forward.kkt_acceleration``): smooth in the state, as
  error control needs.
- ``"rk4"``, ``"rk3"``, ``"midpoint"``, ``"heun2"``, ``"euler"``: one fixed step per ``dt``
  (the tableaus of ``_integrators``), with lcaba by default
  (``forward="exact"`` to use the KKT solve).

Stabilisation: the integrator drifts off the closures by its own error.
With ``stabilisation="projection"`` (default), a state whose closure
residual (max abs) exceeds ``projection_tolerance`` (default 10 % of
``atol``, so that the correction stays below the integrator's error) is
projected back by damped Newton on q, and a velocity with |J v| above the
same tolerance [1/s] by the smallest change of kinetic energy::

    v+ = v - M^-1 J^T (J M^-1 J^T)^+ J v,

solved as one KKT system (M may be singular, the rows redundant). Stored
states inside a step come from the continuous extension and are held the
same way to within ``max(projection_tolerance, atol)``, its own accuracy.
``"baumgarte"`` feeds the closure error back in the exact solve
(J a + Jdot v = -Kd J v - Kp r), ``"both"`` does both, ``"none"`` neither.

The torque law's timing (``law_timing=``): ``"continuous"`` calls it at
every stage, as a continuous-time law; ``"sampled"`` calls it at multiples
of ``control_period`` on the state there and holds the torque until the
next sample (zero-order hold), as a digital controller does; steps end on
the samples. ``Simulation.tau`` holds the torque applied at each stored time.

Singularities (``on_singularity=``, see ``_events``): each accepted step is
checked; a step that goes below ``singularity_tolerance`` is bisected for
the crossing time. ``"continue"`` (default) logs it (a warning for a
gimbal lock, info otherwise), records the event in ``Simulation.events`` and goes on, with the error control
shortening the steps as the motion needs; ``"stop"`` raises a
SimulationError naming the kind, time, joints and smallest singular value,
with the motion up to there. The default goes on because an unactuated or
torque-driven motion passes direct singularities as a matter of course
(the test RSSR's passive swing comes within 5e-5 of one): they concern the
actuators' authority, not the well-posedness of the motion.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable

import numpy as np
import pinocchio as pin

from ._assembly import project_configuration
from ._closures import closure_jacobian, closure_residual, velocity_owners
from ._errors import ClosedLoopError, ParameterError, SimulationError
from ._events import SINGULARITY_POLICIES, SINGULARITY_TOLERANCE, SingularityError, SingularityEvent, SingularityWatch, locate
from ._guards import require_consistent_state
from ._forward import DynamicsSolver, dense_inertia
from ._integrators import TABLEAUS, dense_increment, error_ratio, next_step, rk_step
from ._mechanism import Mechanism

log = logging.getLogger(__name__)

TorqueLaw = Callable[[float, np.ndarray, np.ndarray], np.ndarray]
"""tau = law(t, q, v): actuator torques [N m or N] at time t [s] and state (q, v)."""

STABILISATIONS = ("projection", "baumgarte", "both", "none")
METHODS = ("dopri5", "rk4", "rk3", "midpoint", "heun2", "euler")
LAW_TIMINGS = ("continuous", "sampled")
FORWARD_SOLVES = ("exact", "lcaba")

BAUMGARTE_GAINS = (400.0, 40.0)
"""(Kp [1/s^2], Kd [1/s]) of the closure-error feedback: critically damped at 20 rad/s."""

RTOL, ATOL = 1e-8, 1e-8
"""Default relative and absolute local error tolerances of "dopri5" [-, rad or m, rad/s or m/s]."""

PROJECTION_FRACTION = 0.1
"""The default projection tolerance as a fraction of atol [-]: a step leaves about 1e-2 atol, so a projection every few steps."""

PROJECTION_TOLERANCE = 1e-10
"""The default projection tolerance of the fixed-step methods (which have no atol) [m, rad]."""

START_TOLERANCE = 1e-9
"""Largest closure residual of q0 [m, rad] and of J v0 [m/s, rad/s] (relative to max(1, |v0|)) accepted at the start."""

MIN_STEP = 1e-12
"""Smallest internal step relative to max(1, t) before the error-controlled method gives up [-]."""

MAX_STEPS = 10_000_000
"""Cap on the internal steps of one simulation."""

GRID_SLACK = 1e-9
"""Relative slack in "duration is a whole number of dt" (and of control periods) [-]."""


@dataclasses.dataclass(frozen=True)
class Simulation:
    """A simulated motion on the caller's time grid, with the integrator's own account.

    Attributes:
        t: times k dt, shape (N,) [s].
        q, v: tree states, shape (N, nq), (N, nv).
        tau: the torque applied at each time, shape (N, na): the law's value
            there ("continuous"), or the held sample ("sampled").
        closure_drift: max closure residual (max abs) of the stored states [m, rad].
        step_drift: max closure residual a step left before projection [m, rad].
        method: the integration method.
        steps: accepted internal steps.
        rejected: rejected internal steps (error too large).
        smallest_step, largest_step: of the accepted internal steps [s].
        evaluations: calls of the forward dynamics.
        projections: position projections (internal states and stored ones).
        velocity_projections: velocity projections.
        fallbacks: lcaba calls redone by the exact solve.
        events: the singularities passed (with ``on_singularity="continue"``).
        closest_singularity: kind -> (smallest relative singular value seen at
            an internal step's end, its time [s]): how near each kind came.
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    tau: np.ndarray
    closure_drift: float
    step_drift: float
    method: str = "rk4"
    steps: int = 0
    rejected: int = 0
    smallest_step: float = math.nan
    largest_step: float = math.nan
    evaluations: int = 0
    projections: int = 0
    velocity_projections: int = 0
    fallbacks: int = 0
    events: tuple[SingularityEvent, ...] = ()
    closest_singularity: dict[str, tuple[float, float]] = dataclasses.field(default_factory=dict)


def _whole_multiple(total: float, unit: float, what: str) -> int:
    count = total / unit
    n = int(round(count))
    if n < 1 or abs(count - n) > GRID_SLACK * max(1.0, count):
        raise ParameterError(
            f"{what} is not a whole number of steps: {total!r} s / {unit!r} s = {count:.9g}; "
            f"pass {n * unit!r} s or {(n + 1) * unit!r} s (no last short step is taken)"
        )
    return n


class _Run:
    """The state of one simulation: the solver, the law, the stabilisation and the counters."""

    def __init__(self, mech, law, solver, forward, baumgarte, project, tolerance):
        self.mech, self.law, self.solver = mech, law, solver
        self.model = mech.model
        self.nq, self.nv, self.na = mech.model.nq, mech.model.nv, len(mech.actuated)
        self.kdata = mech.create_data()
        self.baumgarte = baumgarte
        self.accelerate = solver.lcaba if forward == "lcaba" else self.exact
        self.project, self.tolerance = project, tolerance
        self.held: np.ndarray | None = None  # the sampled torque, None for a continuous law
        self.evaluations = self.projections = self.velocity_projections = 0
        self.neutral = pin.neutral(mech.model)
        self.lie_group = mech.model.nq != mech.model.nv

    def exact(self, q, v, tau):
        return self.solver.kkt(q, v, tau, baumgarte=self.baumgarte)

    def torque(self, t, q, v):
        tau = np.asarray(self.law(t, q, v), dtype=float)
        if tau.shape != (self.na,) or not math.isfinite(float(np.sum(tau))):
            raise ParameterError(f"the torque law returned {tau!r} at t = {t:.6g} s; it must return {self.na} finite values")
        return tau

    def rate(self, t, y):
        q, v = y[: self.nq], y[self.nq :]
        tau = self.torque(t, q, v) if self.held is None else self.held
        self.evaluations += 1
        return np.concatenate([v, self.accelerate(q, v, tau)])

    def retract(self, y, delta):
        return np.concatenate([pin.integrate(self.model, y[: self.nq], delta[: self.nv]), y[self.nq :] + delta[self.nv :]])

    def pullback(self, y, delta, k):
        """A stage rate at y (+) delta expressed at y: dIntegrate^-1 on the configuration part."""
        J = pin.dIntegrate(self.model, y[: self.nq], delta[: self.nv], pin.ArgumentPosition.ARG1)
        return np.concatenate([np.linalg.solve(J, k[: self.nv]), k[self.nv :]])

    def coordinates(self, y):
        """(joint coordinates relative to neutral, v): what the error tolerances scale with."""
        return np.concatenate([pin.difference(self.model, self.neutral, y[: self.nq]), y[self.nq :]])

    def residual(self, q) -> float:
        return float(np.abs(closure_residual(self.mech, self.kdata, q)).max(initial=0.0))

    def stabilise(self, y, residual, tolerance=None):
        """y held on the closures (module docstring); returns (y, residual after, changed).

        ``tolerance`` replaces the run's projection tolerance (for stored states between steps).
        """
        if not self.project:
            return y, residual, False
        tolerance = self.tolerance if tolerance is None else tolerance
        q, v = y[: self.nq], y[self.nq :]
        changed = False
        if residual > tolerance:
            q = project_configuration(self.mech, q, tol=0.01 * self.tolerance, data=self.kdata).q
            residual = self.residual(q)
            self.projections += 1
            changed = True
        J = closure_jacobian(self.mech, self.kdata, q)
        Jv = J @ v
        if float(np.abs(Jv).max(initial=0.0)) > tolerance:
            M = dense_inertia(self.model, self.kdata, q)
            m = len(Jv)
            K = np.block([[M, J.T], [J, np.zeros((m, m))]])
            v = v + np.linalg.lstsq(K, np.concatenate([np.zeros(self.nv), -Jv]), rcond=None)[0][: self.nv]
            self.velocity_projections += 1
            changed = True
        return (np.concatenate([q, v]) if changed else y), residual, changed

    def fastest_joint(self, y) -> str:
        v = y[self.nq :]
        bad = np.flatnonzero(~np.isfinite(v))
        i = int(bad[0]) if bad.size else int(np.argmax(np.abs(v)))
        owner = velocity_owners(self.model)[i]
        return f"{owner} ({'non-finite' if bad.size else f'{v[i]:.3g}'} rad/s or m/s)"


def simulate(
    mech: Mechanism,
    q0,
    v0,
    law: TorqueLaw,
    *,
    dt: float,
    duration: float,
    method: str = "dopri5",
    rtol: float = RTOL,
    atol: float = ATOL,
    law_timing: str = "continuous",
    control_period: float | None = None,
    stabilisation: str = "projection",
    projection_tolerance: float | None = None,
    baumgarte: tuple[float, float] = BAUMGARTE_GAINS,
    forward: str | None = None,
    on_singularity: str = "continue",
    singularity_tolerance: float = SINGULARITY_TOLERANCE,
    singularity_watch: SingularityWatch | None = None,
    mu: float | None = None,
    solver: DynamicsSolver | None = None,
) -> Simulation:
    """Integrate the constrained dynamics from (q0, v0) under ``law`` (see the module docstring).

    Args:
        mech: the mechanism.
        q0, v0: the start, on the closures, shape (nq,), (nv,).
        law: tau = law(t, q, v), shape (na,).
        dt: the output step [s] (and the step of the fixed-step methods).
        duration: the simulated time [s]: a whole number of dt.
        method: "dopri5" (error-controlled), "rk4", "rk3", "midpoint", "heun2" or "euler" (fixed step dt).
        rtol, atol: local error tolerances of "dopri5" [-, rad or m, rad/s or m/s].
        law_timing: "continuous" or "sampled" (zero-order hold).
        control_period: the sampling period of a "sampled" law [s]; default dt.
        stabilisation: "projection", "baumgarte", "both" or "none".
        projection_tolerance: residual that triggers a projection [m, rad];
            default 1 % of atol ("dopri5") or 1e-10 (fixed steps).
        baumgarte: (Kp, Kd) for "baumgarte" and "both".
        forward: "exact" (KKT) or "lcaba"; default "exact" for "dopri5"
            and under Baumgarte, "lcaba" for the fixed steps.
        on_singularity: "continue" (log and record) or "stop" (SimulationError).
        singularity_tolerance: relative singular value that is an event [-].
        singularity_watch: the measures to watch (default: direct and inverse;
            ``_simplify`` adds gimbal locks).
        mu: lcaba's damping; None measures it (see _forward).
        solver: a DynamicsSolver to use (its mu and Datas), in every mode.

    Raises:
        ParameterError: on a bad option, step, duration, or a start off the
            closures.
        SimulationError: when a step fails or a singularity stops the run; it
            carries the time, the cause and ``partial``, the Simulation up to
            the last good state.
    """
    for name, value, allowed in (
        ("method", method, METHODS), ("stabilisation", stabilisation, STABILISATIONS),
        ("law_timing", law_timing, LAW_TIMINGS), ("on_singularity", on_singularity, SINGULARITY_POLICIES),
    ):  # fmt: skip
        if value not in allowed:
            raise ParameterError(f"{name} {value!r} is not one of {', '.join(allowed)}")
    if not (dt > 0 and duration > 0 and math.isfinite(dt) and math.isfinite(duration)):
        raise ParameterError(f"dt and duration must be finite and > 0, got dt={dt!r}, duration={duration!r}")
    if not (rtol >= 0 and atol > 0):
        raise ParameterError(f"rtol must be >= 0 and atol > 0, got rtol={rtol!r}, atol={atol!r}")
    adaptive = method == "dopri5"
    use_baumgarte = stabilisation in ("baumgarte", "both")
    forward = forward or ("exact" if adaptive or use_baumgarte else "lcaba")
    if forward not in FORWARD_SOLVES:
        raise ParameterError(f"forward {forward!r} is not one of {', '.join(FORWARD_SOLVES)}")
    if use_baumgarte and forward == "lcaba":
        raise ParameterError("lcaba ignores Baumgarte gains: pass forward='exact' (the default under Baumgarte)")
    steps = _whole_multiple(duration, dt, f"duration {duration!r} s")
    period = dt if control_period is None else control_period
    if law_timing == "sampled":
        if not (period > 0 and math.isfinite(period)):
            raise ParameterError(f"control_period must be finite and > 0, got {period!r}")
        if not adaptive:
            _whole_multiple(period, dt, f"control_period {period!r} s")  # fixed steps end on the samples
    if projection_tolerance is None:
        projection_tolerance = PROJECTION_FRACTION * atol if adaptive else PROJECTION_TOLERANCE
    model = mech.model
    q, v = np.array(q0, dtype=float), np.array(v0, dtype=float)
    if q.shape != (model.nq,) or v.shape != (model.nv,) or not (np.isfinite(q).all() and np.isfinite(v).all()):
        raise ParameterError(f"q0 and v0 must be finite with shapes ({model.nq},), ({model.nv},); got {q.shape}, {v.shape}")
    solver = solver if solver is not None else DynamicsSolver(mech, mu)
    if forward == "lcaba" and not solver.calibrated:
        # The visible calibration step: lcaba's damping is measured at the start state (zero torques).
        solver.calibrate(q, v, np.zeros(len(mech.actuated)))
    run = _Run(mech, law, solver, forward, baumgarte if use_baumgarte else None, stabilisation in ("projection", "both"), projection_tolerance)
    require_consistent_state(run.mech, q, v, tol=START_TOLERANCE, what="simulate", names=("q0", "v0"))
    watch = singularity_watch if singularity_watch is not None else SingularityWatch(mech, q)
    watch.anchor(q)
    return _integrate(run, watch, q, v, dt, steps, method, rtol, atol, law_timing == "sampled", period, on_singularity, singularity_tolerance)


def _integrate(run: _Run, watch, q, v, dt, steps, method, rtol, atol, sampled, period, on_singularity, tolerance) -> Simulation:
    """The one integration loop of every method (see the module docstring)."""
    tableau = TABLEAUS[method]
    adaptive = tableau.embedded
    nq, nv, na = run.nq, run.nv, run.na
    duration = steps * dt
    T = np.empty(steps + 1)
    Q, V, TAU = np.empty((steps + 1, nq)), np.empty((steps + 1, nv)), np.empty((steps + 1, na))
    fallbacks0 = run.solver.fallbacks
    counts = {"steps": 0, "rejected": 0, "smallest": math.inf, "largest": 0.0}
    drift = {"stored": run.residual(q), "step": 0.0}
    events: list[SingularityEvent] = []
    pullback = run.pullback if run.lie_group else None
    output_tolerance = max(run.tolerance, atol)
    stored = 0  # output samples written
    next_sample = 0  # index of the next control sample
    t, y, h, h_try = 0.0, np.concatenate([q, v]), dt, dt

    def result(count: int) -> Simulation:
        return Simulation(
            T[:count].copy(), Q[:count].copy(), V[:count].copy(), TAU[:count].copy(), drift["stored"], drift["step"],
            method, counts["steps"], counts["rejected"], counts["smallest"] if counts["steps"] else math.nan,
            counts["largest"] if counts["steps"] else math.nan, run.evaluations, run.projections,
            run.velocity_projections, run.solver.fallbacks - fallbacks0, tuple(events), dict(closest),
        )  # fmt: skip

    def store(y_k: np.ndarray, residual: float | None = None) -> None:
        """Store y_k; ``residual``: its closure residual when it is already held on the closures."""
        nonlocal stored
        if residual is None:  # a state of the continuous extension: held within its own error, atol
            y_k, residual, _ = run.stabilise(y_k, run.residual(y_k[:nq]), output_tolerance)
        T[stored], Q[stored], V[stored] = stored * dt, y_k[:nq], y_k[nq:]
        TAU[stored] = run.held if sampled else run.torque(stored * dt, y_k[:nq], y_k[nq:])
        drift["stored"] = max(drift["stored"], residual)
        stored += 1

    def sample_if_due(t_now: float, y_now: np.ndarray) -> bool:
        nonlocal next_sample
        if sampled and t_now >= (next_sample - GRID_SLACK) * period:
            run.held = run.torque(t_now, y_now[:nq], y_now[nq:])
            next_sample += 1
            return True
        return False

    first_rate = None
    just_rejected = False
    below = None  # the kind of singularity the last state was below tolerance for
    closest: dict[str, tuple[float, float]] = {}  # kind -> (smallest measure at a step's end, its time)
    try:
        sample_if_due(0.0, y)
        store(y, drift["stored"])
        if adaptive:
            h = _initial_step(run, tableau, t, y, dt, rtol, atol)
        while stored <= steps:
            if counts["steps"] + counts["rejected"] >= MAX_STEPS:
                raise ClosedLoopError(f"{MAX_STEPS} internal steps were not enough (fastest joint {run.fastest_joint(y)})")
            if adaptive:
                end = min(duration, next_sample * period) if sampled else duration
                h_try = min(h, end - t)
                if h_try < MIN_STEP * max(1.0, t):
                    raise ClosedLoopError(
                        f"the error-controlled step fell to {h_try:.3g} s: the motion is singular or stiff here "
                        f"(fastest joint {run.fastest_joint(y)})"
                    )
            try:
                with np.errstate(over="ignore", invalid="ignore"):  # non-finite stages are caught below, not warned about
                    step = rk_step(tableau, run.rate, t, y, h_try, retract=run.retract, pullback=pullback, first_rate=first_rate)
            except (ParameterError, SingularityError):
                raise  # the law's fault, or an event: a shorter step will not help
            except (ClosedLoopError, np.linalg.LinAlgError, FloatingPointError, ValueError, RuntimeError):
                if not adaptive or h_try < 1e3 * MIN_STEP * max(1.0, t):
                    raise
                # A stage state that cannot be solved is a step too long for the motion: shorten it.
                counts["rejected"] += 1
                h = 0.25 * h_try
                continue
            if adaptive:
                x0, x1 = run.coordinates(y), run.coordinates(step.y)
                ratio = error_ratio(step.error, atol + rtol * np.maximum(np.abs(x0), np.abs(x1)))
                if not ratio <= 1.0:
                    counts["rejected"] += 1
                    h = next_step(h_try, ratio, tableau.order, after_rejection=True)
                    first_rate = step.rates[0]
                    just_rejected = True
                    continue
            elif not np.isfinite(step.y).all():
                raise ClosedLoopError(f"the state became non-finite (joint {run.fastest_joint(step.y)})")
            t1 = t + h_try if adaptive else (counts["steps"] + 1) * dt
            counts["steps"] += 1
            counts["smallest"], counts["largest"] = min(counts["smallest"], h_try), max(counts["largest"], h_try)

            def state_at(s: float) -> np.ndarray:
                """The state at t + s h_try: the continuous extension, or the step's end for fixed steps."""
                if not adaptive or s >= 1.0 - 1e-12:
                    return step.y
                return run.retract(y, dense_increment(tableau, step, h_try, s))

            measures = watch.measures(step.y[:nq])
            for key, (value, _) in measures.items():
                if value < closest.get(key, (math.inf,))[0]:
                    closest[key] = (value, t1)
            hit = next(((key, *m) for key, m in measures.items() if m[0] < watch.tolerance_of(key, tolerance)), None)
            # A crossing from a state already below the tolerance is the passage already reported.
            crossed = watch.direct_rank > 0 and below != "direct" and watch.direct_determinant(step.y[:nq]) <= 0.0
            if crossed or (hit is not None and hit[0] != below):
                if crossed:  # through a direct singularity within the step: where the determinant changes sign
                    kind = "direct"
                    if adaptive:
                        s = locate(lambda s: watch.direct_determinant(state_at(s)[:nq]) <= 0.0)
                    else:  # no dense output: the determinant's zero, linear between the step's ends
                        start, end = watch.direct_determinant(y[:nq]), watch.direct_determinant(step.y[:nq])
                        s = start / (start - end)
                else:  # below the tolerance at the step's end: where it went below
                    kind = hit[0]
                    bound = watch.tolerance_of(kind, tolerance)
                    s = locate(lambda s: watch.measures(state_at(s)[:nq])[kind][0] < bound) if adaptive else 1.0
                value, joints = watch.measures(state_at(s)[:nq])[kind]
                events.append(SingularityEvent(kind.split()[0], t + s * h_try, value, joints))
                # A gimbal lock costs accuracy and time and has a remedy: a warning. The others are routine passes.
                log.log(logging.WARNING if events[-1].kind == "gimbal" else logging.INFO, "%s (on_singularity=%r)", events[-1], on_singularity)
                if on_singularity == "stop":
                    while stored <= steps and stored * dt <= events[-1].time:
                        store(state_at((stored * dt - t) / h_try))
                    raise SingularityError(f"{events[-1]}; pass on_singularity='continue' to integrate through it", event=events[-1])
            below = None if hit is None else hit[0]
            watch.anchor(step.y[:nq])
            residual = run.residual(step.y[:nq])
            drift["step"] = max(drift["step"], residual)
            y_next, residual, changed = run.stabilise(step.y, residual)
            # Dense output onto the caller's grid inside the step, under the torque held over it ...
            while adaptive and stored <= steps and (stored * dt - t) / h_try < 1.0 - 1e-12:
                store(state_at((stored * dt - t) / h_try))
            # ... then the step's end: its held-on state, and a new sample if one is due there.
            resampled = sample_if_due(t1, y_next)
            if stored <= steps and stored * dt <= t1 + GRID_SLACK * dt:
                store(y_next, residual)
            if adaptive:
                # No growth right after a rejection (Hairer's rule): it stops the try-reject cycle at a kink of the law.
                proposal = next_step(h_try, ratio, tableau.order, after_rejection=just_rejected)
                just_rejected = False
                h = max(proposal, h) if h_try < h else proposal  # a step cut short by the horizon keeps its length
            t, y = t1, y_next
            # FSAL: the last stage is the rate at the step's end, unless the state or the held torque changed.
            first_rate = np.concatenate([y[nq:], step.rates[-1][nv:]]) if tableau.fsal and not (changed or resampled) else None
    except (ClosedLoopError, np.linalg.LinAlgError, FloatingPointError, ValueError, RuntimeError) as error:
        if isinstance(error, SingularityError):
            raise SimulationError(f"the simulation stopped: {error}", time=error.event.time, cause=error, partial=result(stored)) from error
        kind = "" if isinstance(error, ClosedLoopError) else f"{type(error).__name__}: "
        length = f", {h_try:.3g} s long" if adaptive else ""
        where = f"in the step from t = {t:.6g} s to {t + h_try:.6g} s (output sample {stored} of {steps}{length})" if stored else "at the start"
        raise SimulationError(f"the simulation stopped {where}: {kind}{error}", time=t, cause=error, partial=result(stored)) from error
    return result(steps + 1)


def _initial_step(run: _Run, tableau, t, y, dt, rtol, atol) -> float:
    """Hairer, Norsett and Wanner's starting step (Solving ODEs I, II.4), capped at dt."""
    k0 = run.rate(t, y)
    x0 = run.coordinates(y)
    scale = atol + rtol * np.abs(x0)
    d0, d1 = float(np.abs(x0 / scale).max()), float(np.abs(k0 / scale).max())
    h0 = 1e-6 if d0 < 1e-5 or d1 < 1e-5 else 0.01 * d0 / d1
    k1 = run.rate(t + h0, run.retract(y, h0 * k0))
    d2 = float(np.abs((k1 - k0) / scale).max()) / h0
    h1 = max(1e-6, 1e-3 * h0) if max(d1, d2) <= 1e-15 else (0.01 / max(d1, d2)) ** (1.0 / tableau.order)
    return min(100 * h0, h1, dt)


def mechanical_energy(mech: Mechanism, q, v) -> np.ndarray:
    """T + V of tree states, shape (N,) [J]; V is measured against the model's gravity from the origin."""
    data = mech.create_data()
    q, v = np.atleast_2d(q), np.atleast_2d(v)
    return np.array(
        [pin.computeKineticEnergy(mech.model, data, qk, vk) + pin.computePotentialEnergy(mech.model, data, qk) for qk, vk in zip(q, v)]
    )
