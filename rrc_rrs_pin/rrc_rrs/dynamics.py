"""The 2-RRC/1-RRS's fast dynamics routes: closed-form motion, batched rnea, and the generic layer for the rest.

Equations of motion and conventions: see ``rrc_rrs_pin.closedloop`` (_inverse,
_closures). Here the velocity basis G (v = G theta_dot, J_c G = 0, S G = I)
comes from the closed-form kinematics instead of the closure Jacobian, and
the N samples' rnea runs in one batched C++ call, so that

    tau = G^T rnea(q, v, a)

costs about one bare rnea per sample. The closure rows are 9 of rank 7: the
weld's moments about Y and Z are statically indeterminate (no joint of the
tree turns about those axes), and the minimum-norm reactions report them as 0.

Forward dynamics and simulation are the generic layer's: ``simulate``,
``Simulation`` and ``DynamicsSolver`` are re-exported from it unchanged.
"""

from __future__ import annotations

import dataclasses
import os
import weakref

import numpy as np
import pinocchio as pin

from . import kinematics
from ..closedloop import (
    BAUMGARTE_GAINS,
    STABILISATIONS,
    DynamicsSolver,
    Mechanism,
    Simulation,
    TorqueLaw,
    mechanical_energy,
    simulate,
)
from ..errors import ParameterError
from .reactions import closure_reactions
from .trajectory import PoseSamples
from .working_modes import PAPER_MODE, WorkingMode


@dataclasses.dataclass(frozen=True)
class DrivingTorques:
    """Driving torques along N samples of the 2-RRC/1-RRS.

    Attributes:
        tau: actuator torques, shape (N, 3) [N m].
        reactions: minimum-norm closure reactions lam, shape (N, 9), or None
            when not asked for (world axes, see ``closedloop._closures``).
        motion: the tree's q, v, a, G and the legs' motion.
    """

    tau: np.ndarray
    reactions: np.ndarray | None
    motion: kinematics.TreeMotion


def default_threads() -> int:
    """The cores this process may use: the default thread count of batched calls."""
    return max(1, len(os.sched_getaffinity(0))) if hasattr(os, "sched_getaffinity") else max(1, os.cpu_count() or 1)


class _BatchedRnea:
    """Pinocchio's batched rnea for one model: its ModelPool, built once (it costs ~0.1 ms)."""

    def __init__(self, model: pin.Model):
        self.model = model
        self.gravity = model.gravity.vector.copy()
        self.pools: dict[int, pin.ModelPool] = {}

    def __call__(self, q: np.ndarray, v: np.ndarray, a: np.ndarray, threads: int) -> np.ndarray:
        """rnea at N samples, shape (N, nv); the batch runs in C++ over ``threads`` threads."""
        pool = self.pools.get(threads)
        if pool is None:
            pool = self.pools[threads] = pin.ModelPool(self.model, threads)
        out = np.zeros((self.model.nv, len(q)), order="F")
        pin.rneaInParallel(threads, pool, np.asfortranarray(q.T), np.asfortranarray(v.T), np.asfortranarray(a.T), out)
        return out.T


_BATCHES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _batches(mech: Mechanism) -> tuple[_BatchedRnea, _BatchedRnea]:
    """(with gravity, without gravity) batched rnea of the mechanism's tree, built once per mechanism."""
    batches = _BATCHES.get(mech)
    # A pool copies the model: rebuild it if the caller has changed gravity since.
    if batches is None or not np.array_equal(batches[0].gravity, mech.model.gravity.vector):
        weightless = pin.Model(mech.model)
        weightless.gravity = pin.Motion.Zero()
        batches = _BATCHES[mech] = (_BatchedRnea(mech.model), _BatchedRnea(weightless))
    return batches


def _require_rrc_rrs(mech: Mechanism, what: str) -> None:
    """A one-line error, not an AttributeError, when a closed-form route gets another mechanism."""
    if getattr(mech, "params", None) is None:
        raise ParameterError(
            f"{what} is the 2-RRC/1-RRS's closed-form route and needs its parameters (rrc_rrs_mechanism); for "
            "another mechanism use rrc_rrs_pin.closedloop (inverse_dynamics, trajectory_inverse_dynamics, simulate)"
        )


def _motion_of(mech: Mechanism, samples, mode: WorkingMode) -> kinematics.TreeMotion:
    if isinstance(samples, kinematics.TreeMotion):
        return samples
    return kinematics.motion(mech, samples, mode)


def driving_torques(
    mech: Mechanism,
    samples,
    mode: WorkingMode = PAPER_MODE,
    *,
    reactions: bool = False,
    threads: int | None = None,
) -> DrivingTorques:
    """Constrained inverse dynamics of the 2-RRC/1-RRS along a platform trajectory.

    Args:
        mech: the 2-RRC/1-RRS mechanism (``rrc_rrs_pin.rrc_rrs.model.rrc_rrs_mechanism``).
        samples: platform pose, rate and acceleration at N instants
            (PoseSamples), or the TreeMotion the kinematics already computed.
        mode: the working mode (ignored for a TreeMotion, which has one).
        reactions: also compute the minimum-norm closure reactions (costs a
            closure Jacobian per sample).
        threads: threads of the batched rnea; default: every core available.

    Returns:
        tau (N, 3) [N m], and lam (N, 9) if asked.

    Raises:
        ParameterError: for a mechanism that is not the 2-RRC/1-RRS (use
            ``closedloop.inverse_dynamics`` for any other).
        UnreachablePoseError, SingularConfigurationError: from the kinematics.
    """
    _require_rrc_rrs(mech, "driving_torques")
    motion = _motion_of(mech, samples, mode)
    generalized = _batches(mech)[0](motion.q, motion.v, motion.a, threads or default_threads())
    tau = np.einsum("nvj,nv->nj", motion.G, generalized)
    lam = None
    if reactions:
        lam = closure_reactions(mech, motion, generalized, tau)
    return DrivingTorques(tau, lam, motion)


def driving_torques_from_actuators(
    mech: Mechanism, theta, theta_dot, theta_ddot, mode: WorkingMode = PAPER_MODE
) -> DrivingTorques:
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


def generalized_inertia(mech: Mechanism, pose, mode: WorkingMode = PAPER_MODE, threads: int | None = None) -> np.ndarray:
    """J-hat = G^T M G, the inertia in theta coordinates (Eq. 25), shape (3, 3) or (N, 3, 3) [kg m^2].

    M G is formed column by column as rnea(q, 0, G e_j) on a gravity-free
    copy of the model, which equals M(q) G e_j exactly and runs batched in C++.

    Args:
        mech: the 2-RRC/1-RRS mechanism.
        pose: platform poses, shape (3,) or (N, 3); or the TreeMotion the
            kinematics already computed (its q and G are used, nothing is re-solved).
        mode: the working mode (ignored for a TreeMotion).
        threads: threads of the batched rnea; default: every core available.
    """
    _require_rrc_rrs(mech, "generalized_inertia")
    if isinstance(pose, kinematics.TreeMotion):
        single, q, G = False, pose.q, pose.G
    else:
        single = np.asarray(pose).ndim == 1
        pose = np.atleast_2d(np.asarray(pose, dtype=float))
        q = kinematics.inverse_kinematics(mech, pose, mode).q
        G = kinematics.closed_form_velocity_basis(mech, pose, mode)
    weightless = _batches(mech)[1]
    zero = np.zeros_like(q)
    threads = threads or default_threads()
    MG = np.stack([weightless(q, zero, G[:, :, j], threads) for j in range(G.shape[2])], axis=-1)
    J_hat = np.einsum("nvi,nvj->nij", G, MG)
    J_hat = 0.5 * (J_hat + np.swapaxes(J_hat, 1, 2))  # exact in theory; remove rounding asymmetry
    return J_hat[0] if single else J_hat


INERTIA_ENTRIES = (("J11", 0, 0), ("J22", 1, 1), ("J33", 2, 2), ("J12", 0, 1), ("J13", 0, 2), ("J23", 1, 2))
"""The six distinct entries of J-hat in the paper's order (Table 2)."""


def inertia_entries(J_hat: np.ndarray) -> np.ndarray:
    """The six entries J11, J22, J33, J12, J13, J23 of J-hat (N, 3, 3) -> (N, 6), signed."""
    return np.stack([J_hat[..., i, j] for _, i, j in INERTIA_ENTRIES], axis=-1)


def actuator_angles(mech: Mechanism, q: np.ndarray) -> np.ndarray:
    """theta from tree configurations q, shape (..., nq) -> (..., na)."""
    return mech.actuator_angles(q)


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
        self._q_act = mech.actuated_q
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
    _require_rrc_rrs(mech, "computed_torque")
    duration = trajectory.duration if duration is None else duration
    t = np.linspace(0.0, duration, 2 * int(round(duration / dt)) + 1)
    samples = trajectory.sample(t)
    inverse = driving_torques(mech, samples, mode)
    legs = inverse.motion.legs
    return TabulatedTorqueLaw(mech, t, inverse.tau, legs.theta, legs.theta_dot, kp, kd)


__all__ = [
    "BAUMGARTE_GAINS",
    "INERTIA_ENTRIES",
    "STABILISATIONS",
    "DrivingTorques",
    "DynamicsSolver",
    "Simulation",
    "TabulatedTorqueLaw",
    "TorqueLaw",
    "actuator_angles",
    "computed_torque",
    "default_threads",
    "driving_torques",
    "driving_torques_from_actuators",
    "generalized_inertia",
    "inertia_entries",
    "mechanical_energy",
    "simulate",
]
