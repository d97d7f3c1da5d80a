"""Constrained dynamics of a closed-loop mechanism: inverse, forward, simulation.

Equations of motion of the tree with its closures (rows J_c, see closures.py):

    M(q) a + h(q, v) = S^T tau + J_c^T lam,     J_c v = 0,     J_c a + Jdot_c v = 0

where S selects the actuated joints and lam is the closure reaction: for each
closure, the force (3d) or wrench (6d, force then moment) that frame2's body
exerts on frame1's body, in world axes at the closure point [N, N m].

Inverse dynamics (Pinocchio has none for closed loops, its issue #2356). With
v = G theta_dot (J_c G = 0, S G = I), premultiplying by G^T removes lam:

    tau = G^T rnea(q, v, a).

tau is unique. lam solves J_c^T lam = rnea - S^T tau; here J_c has 9 rows of
rank 7, so lam is determined only up to the 2-dimensional left null space of
J_c. The redundant rows are the weld's moments about Y and Z: no joint of the
tree turns about those axes, so those two moment components are statically
indeterminate. The library reports the minimum-norm lam, in which they are 0.

Forward dynamics uses Pinocchio's loop-constrained ABA (``lcaba``), with a
proximal damping mu > 0 because the rows are redundant (mu = 0 gives NaN);
``constraintDynamics`` serves as its cross-check and for Baumgarte feedback.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable

import numpy as np
import pinocchio as pin

from . import closures, kinematics
from .errors import ParameterError, RrcRrsError
from .model import Mechanism
from .trajectory import PoseSamples
from .working_modes import PAPER_MODE, WorkingMode

PROXIMAL_MU = 1e-3
"""Proximal damping of lcaba/constraintDynamics [-].

It must be > 0 since the closure rows are redundant. The proximal iterations
converge to the exact constrained solution for any mu > 0; mu only trades
iterations for conditioning. Measured on this mechanism, lcaba's error in a
against the closed form is 1e-4 at mu = 1e-10, 8e-9 at 1e-6 and 2e-12 at
1e-3 (8 iterations), so 1e-3 it is.
"""

PROXIMAL_ACCURACY = 1e-13
"""Target accuracy of the proximal iterations."""

PROXIMAL_MAX_ITER = 100


@dataclasses.dataclass(frozen=True)
class InverseDynamics:
    """Driving torques along N samples.

    Attributes:
        tau: actuator torques, shape (N, na) [N m].
        reactions: minimum-norm closure reactions lam, shape (N, m), or None
            when not asked for (see the module docstring for the convention).
        motion: the tree's q, v, a, G and the legs' motion.
    """

    tau: np.ndarray
    reactions: np.ndarray | None
    motion: kinematics.TreeMotion


def _rnea_samples(model: pin.Model, q: np.ndarray, v: np.ndarray, a: np.ndarray, threads: int) -> np.ndarray:
    """rnea at N samples, shape (N, nv), by Pinocchio's batched ``rneaInParallel``.

    The batch runs in C++ (over ``threads`` threads), so no Python loop sets
    the per-sample cost of the inverse dynamics.
    """
    pool = pin.ModelPool(model, threads)
    out = np.zeros((model.nv, len(q)), order="F")
    pin.rneaInParallel(threads, pool, np.asfortranarray(q.T), np.asfortranarray(v.T), np.asfortranarray(a.T), out)
    return out.T


def default_threads() -> int:
    """The cores this process may use: the default thread count of batched calls."""
    return max(1, len(os.sched_getaffinity(0))) if hasattr(os, "sched_getaffinity") else max(1, os.cpu_count() or 1)


def reactions_from_generalized(mech: Mechanism, data: pin.Data, q: np.ndarray, residual_force: np.ndarray) -> np.ndarray:
    """Minimum-norm lam with J_c^T lam = residual_force (= rnea - S^T tau), shape (m,)."""
    J = closures.closure_jacobian(mech, data, q)
    return np.linalg.lstsq(J.T, residual_force, rcond=None)[0]


def driving_torques(
    mech: Mechanism,
    samples: PoseSamples,
    mode: WorkingMode = PAPER_MODE,
    *,
    reactions: bool = False,
    threads: int | None = None,
) -> InverseDynamics:
    """Constrained inverse dynamics along a platform trajectory.

    Args:
        mech: the 2-RRC/1-RRS mechanism.
        samples: platform pose, rate and acceleration at N instants.
        mode: the working mode.
        reactions: also compute the minimum-norm closure reactions (costs a
            closure Jacobian per sample).
        threads: threads of the batched rnea; default: every core available.

    Returns:
        tau (N, 3) [N m], and lam (N, 9) if asked.

    Raises:
        UnreachablePoseError, SingularConfigurationError: from the kinematics.
    """
    motion = kinematics.tree_motion(mech, samples.pose, samples.pose_dot, samples.pose_ddot, mode)
    generalized = _rnea_samples(mech.model, motion.q, motion.v, motion.a, threads or default_threads())
    tau = np.einsum("nvj,nv->nj", motion.G, generalized)
    lam = None
    if reactions:
        data = mech.create_data()
        residual = generalized.copy()
        residual[:, mech.actuated_v] -= tau
        lam = np.array([reactions_from_generalized(mech, data, q, r) for q, r in zip(motion.q, residual)])
    return InverseDynamics(tau, lam, motion)


def driving_torques_from_actuators(
    mech: Mechanism, theta, theta_dot, theta_ddot, mode: WorkingMode = PAPER_MODE
) -> InverseDynamics:
    """Inverse dynamics of one actuator state (theta, theta_dot, theta_ddot) [rad, rad/s, rad/s^2].

    Forward kinematics gives the pose, the forward velocity and acceleration
    maps its derivatives, and :func:`driving_torques` does the rest, with the
    minimum-norm reactions.
    """
    fk = kinematics.forward_kinematics(mech, theta, mode)
    pose_dot = kinematics.platform_rates(mech.params, fk.pose, theta_dot, mode)
    pose_ddot = kinematics.platform_accelerations(mech.params, fk.pose, pose_dot, theta_ddot, mode)
    samples = PoseSamples(np.zeros(1), fk.pose[None], pose_dot[None], pose_ddot[None])
    return driving_torques(mech, samples, mode, reactions=True)


@dataclasses.dataclass(frozen=True)
class StateInverseDynamics:
    """Inverse dynamics of one tree state, from the numerical closure Jacobian.

    Attributes:
        tau: actuator torques, shape (na,) [N m].
        reactions: minimum-norm closure reactions, shape (m,).
        G: the velocity basis, shape (nv, na).
        balance_residual: |M a + h - S^T tau - J_c^T lam|, which vanishes
            when a is consistent with the closures [N, N m].
    """

    tau: np.ndarray
    reactions: np.ndarray
    G: np.ndarray
    balance_residual: float


def inverse_dynamics(mech: Mechanism, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> StateInverseDynamics:
    """Generic constrained inverse dynamics of one state (q, v, a) on the closures.

    Works for any Mechanism: G comes from the closure Jacobian
    (closures.velocity_basis), not from a closed form.
    """
    data = mech.create_data()
    J = closures.closure_jacobian(mech, data, q)
    G = closures.velocity_basis(mech, J)
    generalized = pin.rnea(mech.model, data, q, v, a).copy()
    tau = G.T @ generalized
    residual = generalized.copy()
    residual[mech.actuated_v] -= tau
    lam = np.linalg.lstsq(J.T, residual, rcond=None)[0]
    return StateInverseDynamics(tau, lam, G, float(np.linalg.norm(J.T @ lam - residual)))


def generalized_inertia(mech: Mechanism, pose, mode: WorkingMode = PAPER_MODE, threads: int | None = None) -> np.ndarray:
    """J-hat = G^T M G, the inertia in theta coordinates (Eq. 25), shape (3, 3) or (N, 3, 3) [kg m^2].

    M G is formed column by column as rnea(q, 0, G e_j) on a gravity-free
    copy of the model, which equals M(q) G e_j exactly and runs batched in C++.
    """
    single = np.asarray(pose).ndim == 1
    pose = np.atleast_2d(np.asarray(pose, dtype=float))
    ik = kinematics.inverse_kinematics(mech, pose, mode)
    G = kinematics.closed_form_velocity_basis(mech, pose, mode)
    weightless = pin.Model(mech.model)
    weightless.gravity = pin.Motion.Zero()
    zero = np.zeros_like(ik.q)
    MG = np.stack([_rnea_samples(weightless, ik.q, zero, G[:, :, j], threads or default_threads()) for j in range(3)], axis=-1)
    J_hat = np.einsum("nvi,nvj->nij", G, MG)
    J_hat = 0.5 * (J_hat + np.swapaxes(J_hat, 1, 2))  # exact in theory; remove rounding asymmetry
    return J_hat[0] if single else J_hat


INERTIA_ENTRIES = (("J11", 0, 0), ("J22", 1, 1), ("J33", 2, 2), ("J12", 0, 1), ("J13", 0, 2), ("J23", 1, 2))
"""The six distinct entries of J-hat in the paper's order (Table 2)."""


def inertia_entries(J_hat: np.ndarray) -> np.ndarray:
    """The six entries J11, J22, J33, J12, J13, J23 of J-hat (N, 3, 3) -> (N, 6), signed."""
    return np.stack([J_hat[..., i, j] for _, i, j in INERTIA_ENTRIES], axis=-1)


# --- Forward dynamics -------------------------------------------------------


class DynamicsSolver:
    """Pinocchio workspace for repeated constrained forward dynamics of one mechanism.

    Holds the Data, the constraint datas and the proximal settings, so that a
    simulation loop allocates nothing per call.
    """

    def __init__(self, mech: Mechanism, mu: float = PROXIMAL_MU, baumgarte: tuple[float, float] | None = None):
        """Args:
            mech: the mechanism.
            mu: proximal damping, > 0.
            baumgarte: (Kp [1/s^2], Kd [1/s]) closure-error feedback for
                :meth:`constraint_dynamics`; lcaba in pin 4.1 ignores these gains.
        """
        if not mu > 0:
            raise ParameterError(f"proximal mu must be > 0 (the closure rows are redundant), got {mu!r}")
        self.mech = mech
        self.mu = mu
        self.cmodels = mech.constraint_models
        if baumgarte is not None:
            kp, kd = baumgarte
            if not (kp >= 0 and kd >= 0):
                raise ParameterError(f"Baumgarte gains must be >= 0, got Kp={kp!r}, Kd={kd!r}")
            copies = []
            for cm in mech.constraint_models:
                copy = pin.RigidConstraintModel(
                    cm.type, mech.model, cm.joint1_id, cm.joint1_placement, cm.joint2_id, cm.joint2_placement, cm.reference_frame
                )
                copy.m_baumgarte_parameters.Kp, copy.m_baumgarte_parameters.Kd = float(kp), float(kd)
                copies.append(copy)
            self.cmodels = pin.StdVec_RigidConstraintModel(copies)
        self.data = mech.create_data()
        self.cdatas = mech.create_constraint_datas()
        pin.computeJointMinimalOrdering(mech.model, self.data, mech.constraint_models)
        self.settings = pin.ProximalSettings(PROXIMAL_ACCURACY, mu, PROXIMAL_MAX_ITER)
        self._S_T = mech.selection.T
        self._cd_data = self._cd_cdatas = None
        # pin 4.1's lcaba, reusing one Data, alternates between right and wrong
        # accelerations when a closure is attached to the universe (seen on the
        # welded xArm7 here: 4e-12, then 26 rad/s^2 off, then 4e-12 ...). A
        # fresh Data per call is right every time; closures between two moving
        # bodies, as in the 2-RRC/1-RRS, do not show the fault.
        self._fresh_data = any(cm.joint1_id == 0 or cm.joint2_id == 0 for cm in mech.constraint_models)

    def generalized_torque(self, tau: np.ndarray) -> np.ndarray:
        """S^T tau, shape (nv,)."""
        return self._S_T @ tau

    def lcaba(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Tree acceleration a under actuator torques tau, by Pinocchio's lcaba."""
        if self._fresh_data:
            self.data = self.mech.create_data()
            pin.computeJointMinimalOrdering(self.mech.model, self.data, self.mech.constraint_models)
        a = pin.lcaba(
            self.mech.model, self.data, q, v, self._S_T @ tau, self.mech.constraint_models, self.cdatas, self.settings
        )
        if not np.all(np.isfinite(a)):
            raise RrcRrsError("lcaba returned a non-finite acceleration (singular configuration or mu too small)")
        return a

    def constraint_dynamics(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Tree acceleration a by Pinocchio's constraintDynamics (a cross-check of lcaba).

        It runs on a Data of its own: sharing lcaba's, whose joint ordering
        computeJointMinimalOrdering set, gives wrong accelerations.
        """
        if self._cd_data is None:
            self._cd_data = self.mech.create_data()
            self._cd_cdatas = pin.StdVec_RigidConstraintData([cm.createData() for cm in self.cmodels])
            pin.initConstraintDynamics(self.mech.model, self._cd_data, self.cmodels, self._cd_cdatas)
        a = pin.constraintDynamics(
            self.mech.model, self._cd_data, q, v, self._S_T @ tau, self.cmodels, self._cd_cdatas, self.settings
        )
        if not np.all(np.isfinite(a)):
            raise RrcRrsError("constraintDynamics returned a non-finite acceleration (singular mass matrix?)")
        return a.copy()


@dataclasses.dataclass(frozen=True)
class ForwardDynamics:
    """Constrained forward dynamics of one state.

    Attributes:
        a: tree acceleration, shape (nv,).
        theta_ddot: actuator accelerations S a, shape (na,) [rad/s^2].
        reactions: minimum-norm closure reactions lam, shape (m,), in the
            convention of the module docstring.
    """

    a: np.ndarray
    theta_ddot: np.ndarray
    reactions: np.ndarray


def forward_dynamics(mech: Mechanism, q: np.ndarray, v: np.ndarray, tau: np.ndarray, mu: float = PROXIMAL_MU) -> ForwardDynamics:
    """theta_ddot (with a and lam) from the state (q, v) and actuator torques tau, by lcaba."""
    solver = DynamicsSolver(mech, mu)
    a = solver.lcaba(q, v, tau)
    residual = pin.rnea(mech.model, solver.data, q, v, a).copy() - solver.generalized_torque(tau)
    lam = reactions_from_generalized(mech, solver.data, q, residual)
    return ForwardDynamics(a, a[mech.actuated_v], lam)


# --- Simulation -------------------------------------------------------------

TorqueLaw = Callable[[float, np.ndarray, np.ndarray], np.ndarray]
"""tau = law(t, q, v): actuator torques [N m] at time t [s] and state (q, v)."""


class TabulatedTorqueLaw:
    """Torques known on a time grid, e.g. feed-forward from inverse dynamics, plus optional PD on theta.

    tau(t) = tau_ff(t) + kp (theta_d(t) - theta) + kd (theta_dot_d(t) - theta_dot),
    with the tabulated values interpolated linearly between grid times (exact
    on the grid, which a fixed-step simulation with dt a multiple of the grid
    spacing hits every time).
    """

    def __init__(self, mech: Mechanism, t, tau_ff, theta_d=None, theta_dot_d=None, kp: float = 0.0, kd: float = 0.0):
        self.t = np.asarray(t, dtype=float)
        self.tau_ff = np.asarray(tau_ff, dtype=float)
        self.kp, self.kd = float(kp), float(kd)
        feedback = bool(self.kp or self.kd)
        if feedback and (theta_d is None or theta_dot_d is None):
            raise ParameterError("PD feedback needs the desired theta and theta_dot")
        na = self.tau_ff.shape[1]
        # One table, so that one lookup per call serves all three signals.
        columns = [self.tau_ff] + ([np.asarray(theta_d, float), np.asarray(theta_dot_d, float)] if feedback else [])
        self._table = np.hstack(columns)
        self._na = na
        self._feedback = feedback
        steps = np.diff(self.t)
        self._step = float(steps[0]) if len(steps) and np.allclose(steps, steps[0], rtol=1e-9, atol=0) else None
        self._q_act = np.array([mech.joint_index_q(name) for name in mech.actuated])
        self._v_act = mech.actuated_v

    def _row(self, t: float) -> np.ndarray:
        if self._step is not None:
            k = int(round((t - self.t[0]) / self._step))
            if 0 <= k < len(self.t) and abs(self.t[k] - t) < 1e-9 * max(1.0, abs(t)):
                return self._table[k]
        return np.array([np.interp(t, self.t, column) for column in self._table.T])

    def __call__(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        row = self._row(t)
        na = self._na
        if not self._feedback:
            return row[:na].copy()
        return row[:na] + self.kp * (row[na : 2 * na] - q[self._q_act]) + self.kd * (row[2 * na :] - v[self._v_act])


def computed_torque(
    mech: Mechanism,
    trajectory,
    dt: float,
    mode: WorkingMode = PAPER_MODE,
    kp: float = 400.0,
    kd: float = 20.0,
    duration: float | None = None,
) -> TabulatedTorqueLaw:
    """Computed torque with PD on theta along ``trajectory``, tabulated on the RK4 half-step grid.

    The defaults Kp = 400 N m/rad and Kd = 20 N m s/rad dominate the
    mechanism's gravity stiffness along the paper's example (about -150 N m/rad),
    which makes open-loop feed-forward diverge within seconds.
    """
    duration = trajectory.duration if duration is None else duration
    t = np.linspace(0.0, duration, 2 * int(round(duration / dt)) + 1)
    samples = trajectory.sample(t)
    inverse = driving_torques(mech, samples, mode)
    legs = inverse.motion.legs
    return TabulatedTorqueLaw(mech, t, inverse.tau, legs.theta, legs.theta_dot, kp, kd)


@dataclasses.dataclass(frozen=True)
class Simulation:
    """A simulated motion.

    Attributes:
        t: times, shape (N,) [s].
        q, v: tree states, shape (N, nq), (N, nv).
        tau: the torques applied over each step (at its start), shape (N, na) [N m].
        closure_drift: max closure residual of the stored states [m, rad].
        step_drift: max closure residual an RK4 step left before stabilisation [m, rad].
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    tau: np.ndarray
    closure_drift: float
    step_drift: float


def actuator_angles(mech: Mechanism, q: np.ndarray) -> np.ndarray:
    """theta from tree configurations q, shape (..., nq) -> (..., na)."""
    return np.asarray(q)[..., [mech.joint_index_q(name) for name in mech.actuated]]


STABILISATIONS = ("projection", "baumgarte", "both", "none")

BAUMGARTE_GAINS = (400.0, 40.0)
"""(Kp [1/s^2], Kd [1/s]) of the closure-error feedback: critically damped at 20 rad/s."""


def simulate(
    mech: Mechanism,
    q0: np.ndarray,
    v0: np.ndarray,
    torque_law: TorqueLaw,
    *,
    dt: float,
    duration: float,
    stabilisation: str = "projection",
    projection_tolerance: float = 1e-12,
    baumgarte: tuple[float, float] = BAUMGARTE_GAINS,
    mu: float = PROXIMAL_MU,
) -> Simulation:
    """Integrate the constrained dynamics from (q0, v0) under ``torque_law``.

    The integrator is classical fixed-step RK4 on (q, v), with q advanced by
    Pinocchio's ``integrate``: its O(dt^4) global error keeps a 1 ms step far
    below the 1e-6 rad tracking budget, where semi-implicit Euler would not.
    lcaba's Baumgarte gains default to 0, so RK4 alone drifts off the closures
    by its truncation error; with ``stabilisation="projection"`` each step
    ends with a Newton projection of q onto the closures (to
    ``projection_tolerance``) and a least-squares projection of v onto
    J_c v = 0. ``"baumgarte"`` instead feeds the closure error back into the
    constraint acceleration (Kp e + Kd e_dot, gains ``baumgarte``) through
    Pinocchio's constraintDynamics, since lcaba ignores those gains; ``"both"``
    does both, and ``"none"`` leaves the drift in, to measure it.

    Raises:
        ParameterError: on a bad step, duration or stabilisation name.
        ClosureError: when a projection fails to converge.
    """
    if stabilisation not in STABILISATIONS:
        raise ParameterError(f"stabilisation {stabilisation!r} is not one of {', '.join(STABILISATIONS)}")
    if not (dt > 0 and duration > 0):
        raise ParameterError(f"dt and duration must be > 0, got dt={dt!r}, duration={duration!r}")
    model = mech.model
    use_baumgarte = stabilisation in ("baumgarte", "both")
    project = stabilisation in ("projection", "both")
    solver = DynamicsSolver(mech, mu, baumgarte if use_baumgarte else None)
    forward = solver.constraint_dynamics if use_baumgarte else solver.lcaba
    kdata = mech.create_data()
    steps = int(round(duration / dt))
    q, v = np.array(q0, dtype=float), np.array(v0, dtype=float)
    Q, V, TAU = np.empty((steps + 1, model.nq)), np.empty((steps + 1, model.nv)), np.empty((steps + 1, len(mech.actuated)))
    step_drift = 0.0
    drift = float(np.max(np.abs(closures.closure_residual(mech, kdata, q))))
    integrate = pin.integrate

    def accel(t, q, v):
        return forward(q, v, torque_law(t, q, v))

    for k in range(steps + 1):
        t = k * dt
        Q[k], V[k] = q, v
        TAU[k] = torque_law(t, q, v)
        if k == steps:
            break
        a1 = accel(t, q, v)
        q2, v2 = integrate(model, q, 0.5 * dt * v), v + 0.5 * dt * a1
        a2 = accel(t + 0.5 * dt, q2, v2)
        q3, v3 = integrate(model, q, 0.5 * dt * v2), v + 0.5 * dt * a2
        a3 = accel(t + 0.5 * dt, q3, v3)
        q4, v4 = integrate(model, q, dt * v3), v + dt * a3
        a4 = accel(t + dt, q4, v4)
        q = integrate(model, q, dt / 6 * (v + 2 * v2 + 2 * v3 + v4))
        v = v + dt / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        residual = float(np.max(np.abs(closures.closure_residual(mech, kdata, q))))
        step_drift = max(step_drift, residual)
        if project:
            if residual > projection_tolerance:
                q = closures.project_configuration(mech, q, tol=projection_tolerance, data=kdata).q
                residual = float(np.max(np.abs(closures.closure_residual(mech, kdata, q))))
            J = closures.closure_jacobian(mech, kdata, q)
            v = v - np.linalg.lstsq(J, J @ v, rcond=None)[0]
        drift = max(drift, residual)
    t = dt * np.arange(steps + 1)
    return Simulation(t, Q, V, TAU, drift, step_drift)


def mechanical_energy(mech: Mechanism, q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """T + V of tree states, shape (N,) [J], by Pinocchio (V is zero on the OXY plane)."""
    data = mech.create_data()
    q, v = np.atleast_2d(q), np.atleast_2d(v)
    return np.array(
        [pin.computeKineticEnergy(mech.model, data, qk, vk) + pin.computePotentialEnergy(mech.model, data, qk) for qk, vk in zip(q, v)]
    )


__all__ = [
    "DynamicsSolver",
    "ForwardDynamics",
    "INERTIA_ENTRIES",
    "InverseDynamics",
    "Simulation",
    "StateInverseDynamics",
    "TabulatedTorqueLaw",
    "actuator_angles",
    "computed_torque",
    "driving_torques",
    "driving_torques_from_actuators",
    "forward_dynamics",
    "generalized_inertia",
    "inertia_entries",
    "inverse_dynamics",
    "mechanical_energy",
    "simulate",
]
