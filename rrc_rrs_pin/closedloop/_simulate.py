"""Simulation of a closed-loop mechanism: fixed-step RK4 on the tree, held on the closures.

The integrator is classical RK4 on (q, v), with q moved by Pinocchio's
``integrate``. On joints whose configuration is a Lie group with nq != nv
(a ``JointModelSpherical``'s quaternion) the stage rates are mapped back to
the start's tangent space by the inverse of ``dIntegrate`` (Runge-Kutta-Munthe-Kaas),
which keeps RK4's fourth order; true ball joints have no gimbal lock, where
three revolutes' rates explode.

lcaba's Baumgarte gains are 0, so RK4 alone drifts off the closures by its
truncation error. With ``stabilisation="projection"``, a step whose closure
residual exceeds ``projection_tolerance`` ends with a damped-Newton
projection of q onto the closures and a least-squares projection of v onto
J v = 0. ``"baumgarte"`` instead feeds the closure error back through
Pinocchio's constraintDynamics, ``"both"`` does both, ``"none"`` neither.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np
import pinocchio as pin

from ._assembly import project_configuration
from ._closures import closure_jacobian, closure_residual
from ._errors import ParameterError, ClosedLoopError, SimulationError
from ._forward import DynamicsSolver
from ._mechanism import Mechanism

TorqueLaw = Callable[[float, np.ndarray, np.ndarray], np.ndarray]
"""tau = law(t, q, v): actuator torques [N m or N] at time t [s] and state (q, v)."""

STABILISATIONS = ("projection", "baumgarte", "both", "none")

BAUMGARTE_GAINS = (400.0, 40.0)
"""(Kp [1/s^2], Kd [1/s]) of the closure-error feedback: critically damped at 20 rad/s."""

PROJECTION_TOLERANCE = 1e-10
"""Closure residual (max abs) above which a step is projected back [m, rad]."""


@dataclasses.dataclass(frozen=True)
class Simulation:
    """A simulated motion.

    Attributes:
        t: times, shape (N,) [s].
        q, v: tree states, shape (N, nq), (N, nv).
        tau: the torques applied over each step (at its start), shape (N, na).
        closure_drift: max closure residual (max abs) of the stored states [m, rad].
        step_drift: max closure residual an RK4 step left before projection [m, rad].
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    tau: np.ndarray
    closure_drift: float
    step_drift: float


def _stage_rate(model: pin.Model, q: np.ndarray, theta: np.ndarray, v: np.ndarray) -> np.ndarray:
    """d(theta)/dt with q(t) = q (+) theta(t) moving at velocity v: dIntegrate^-1 v."""
    return np.linalg.solve(pin.dIntegrate(model, q, theta, pin.ArgumentPosition.ARG1), v)


def simulate(
    mech: Mechanism,
    q0,
    v0,
    law: TorqueLaw,
    *,
    dt: float,
    duration: float,
    stabilisation: str = "projection",
    projection_tolerance: float = PROJECTION_TOLERANCE,
    baumgarte: tuple[float, float] = BAUMGARTE_GAINS,
    mu: float | None = None,
    solver: DynamicsSolver | None = None,
) -> Simulation:
    """Integrate the constrained dynamics from (q0, v0) under ``law`` (see the module docstring).

    Args:
        mech: the mechanism.
        q0, v0: the start, on the closures, shape (nq,), (nv,).
        law: tau = law(t, q, v), shape (na,).
        dt: the step [s].
        duration: the simulated time [s].
        stabilisation: "projection", "baumgarte", "both" or "none".
        projection_tolerance: residual that triggers a projection [m, rad].
        baumgarte: (Kp, Kd) for "baumgarte" and "both".
        mu: lcaba's damping; None measures it (see _forward).
        solver: a DynamicsSolver to reuse (its mu and Datas).

    Raises:
        ParameterError: on a bad step, duration, stabilisation or start.
        SimulationError: when a step fails; it carries the time the step
            started from, the cause and ``partial``, the Simulation up to
            that time (the last good state).
    """
    if stabilisation not in STABILISATIONS:
        raise ParameterError(f"stabilisation {stabilisation!r} is not one of {', '.join(STABILISATIONS)}")
    if not (dt > 0 and duration > 0 and math.isfinite(dt) and math.isfinite(duration)):
        raise ParameterError(f"dt and duration must be finite and > 0, got dt={dt!r}, duration={duration!r}")
    model = mech.model
    q, v = np.array(q0, dtype=float), np.array(v0, dtype=float)
    if q.shape != (model.nq,) or v.shape != (model.nv,) or not (np.isfinite(q).all() and np.isfinite(v).all()):
        raise ParameterError(f"q0 and v0 must be finite with shapes ({model.nq},), ({model.nv},); got {q.shape}, {v.shape}")
    use_baumgarte = stabilisation in ("baumgarte", "both")
    project = stabilisation in ("projection", "both")
    if solver is None or use_baumgarte:
        solver = DynamicsSolver(mech, mu, baumgarte if use_baumgarte else None)
    forward = solver.constraint_dynamics if use_baumgarte else solver.lcaba
    kdata = mech.create_data()
    steps = int(round(duration / dt))
    na = len(mech.actuated)
    Q, V, TAU = np.empty((steps + 1, model.nq)), np.empty((steps + 1, model.nv)), np.empty((steps + 1, na))
    lie_group = model.nq != model.nv
    integrate = pin.integrate
    step_drift = 0.0
    drift = float(np.abs(closure_residual(mech, kdata, q)).max(initial=0.0))

    def torque(t, q, v):
        tau = np.asarray(law(t, q, v), dtype=float)
        if tau.shape != (na,) or not math.isfinite(float(np.sum(tau))):
            raise ParameterError(f"the torque law returned {tau!r} at t = {t:.6g} s; it must return {na} finite values")
        return tau

    def accel(t, q, v):
        return forward(q, v, torque(t, q, v))

    def partial(k: int) -> Simulation:
        return Simulation(dt * np.arange(k), Q[:k].copy(), V[:k].copy(), TAU[:k].copy(), drift, step_drift)

    for k in range(steps + 1):
        t = k * dt
        Q[k], V[k] = q, v
        try:
            TAU[k] = torque(t, q, v)
            if k == steps:
                break
            a1 = accel(t, q, v)
            th2, v2 = 0.5 * dt * v, v + 0.5 * dt * a1
            q2 = integrate(model, q, th2)
            a2 = accel(t + 0.5 * dt, q2, v2)
            r2 = _stage_rate(model, q, th2, v2) if lie_group else v2
            th3, v3 = 0.5 * dt * r2, v + 0.5 * dt * a2
            q3 = integrate(model, q, th3)
            a3 = accel(t + 0.5 * dt, q3, v3)
            r3 = _stage_rate(model, q, th3, v3) if lie_group else v3
            th4, v4 = dt * r3, v + dt * a3
            q4 = integrate(model, q, th4)
            a4 = accel(t + dt, q4, v4)
            r4 = _stage_rate(model, q, th4, v4) if lie_group else v4
            q_next = integrate(model, q, dt / 6 * (v + 2 * r2 + 2 * r3 + r4))
            v_next = v + dt / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
            if not math.isfinite(float(np.sum(q_next)) + float(np.sum(v_next))):
                raise ClosedLoopError("the state became non-finite")
            residual = float(np.abs(closure_residual(mech, kdata, q_next)).max(initial=0.0))
            step_drift = max(step_drift, residual)
            if project and residual > projection_tolerance:
                q_next = project_configuration(mech, q_next, tol=0.01 * projection_tolerance, data=kdata).q
                residual = float(np.abs(closure_residual(mech, kdata, q_next)).max(initial=0.0))
                J = closure_jacobian(mech, kdata, q_next)
                v_next = v_next - np.linalg.lstsq(J, J @ v_next, rcond=None)[0]
        except ClosedLoopError as error:
            raise SimulationError(
                f"the simulation stopped in the step from t = {t:.6g} s to {t + dt:.6g} s (step {k + 1} of {steps}): {error}",
                time=t, cause=error, partial=partial(k + 1),
            ) from error
        q, v = q_next, v_next
        drift = max(drift, residual)
    return Simulation(dt * np.arange(steps + 1), Q, V, TAU, drift, step_drift)


def mechanical_energy(mech: Mechanism, q, v) -> np.ndarray:
    """T + V of tree states, shape (N,) [J]; V is measured against the model's gravity from the origin."""
    data = mech.create_data()
    q, v = np.atleast_2d(q), np.atleast_2d(v)
    return np.array(
        [pin.computeKineticEnergy(mech.model, data, qk, vk) + pin.computePotentialEnergy(mech.model, data, qk) for qk, vk in zip(q, v)]
    )
