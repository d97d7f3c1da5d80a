"""The 2-RRC/1-RRS's dynamics: its closed-form motion plugged into the generic layer's batched routines.

Equations of motion and conventions: see ``rrc_rrs_pin.closedloop`` (_inverse,
_batched, _closures). The maths is the generic layer's
(``closedloop.batched_inverse_dynamics``, ``closedloop.generalized_inertia``):

    tau = G^T rnea(q, v, a),    J-hat = G^T M G,

with the N samples' rnea in one batched C++ call. What is specific here is
the fast specialisation: the motion (q, v, a and the velocity basis G,
v = G theta_dot, J_c G = 0, S G = I) comes from the closed-form kinematics
as a ``TreeMotion`` instead of assembly and closure Jacobians, and the
reactions from the closed-form J_c (``reactions``). Any other mechanism's
``closedloop.Motion`` is accepted too, so tau costs about one bare rnea
per sample for every mechanism. The closure rows are 9 of rank 7: the
weld's moments about Y and Z are statically indeterminate (no joint of the
tree turns about those axes), and the minimum-norm reactions report them as 0.

Forward dynamics and simulation are the generic layer's: ``simulate``,
``Simulation`` and ``DynamicsSolver`` are re-exported from it unchanged.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .. import closedloop
from . import kinematics
from ..closedloop import (
    BAUMGARTE_GAINS,
    STABILISATIONS,
    DynamicsSolver,
    Mechanism,
    Simulation,
    TorqueLaw,
    default_threads,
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
        motion: the tree's q, v, a, G (and, from the closed form, the legs' motion).
    """

    tau: np.ndarray
    reactions: np.ndarray | None
    motion: closedloop.Motion


def _require_rrc_rrs(mech: Mechanism, what: str) -> None:
    """A one-line error, not an AttributeError, when a closed-form route gets another mechanism without its motion."""
    if getattr(mech, "params", None) is None:
        raise ParameterError(
            f"{what} is the 2-RRC/1-RRS's closed-form route and needs its parameters (rrc_rrs_mechanism); for "
            "another mechanism pass a closedloop.Motion (closedloop.actuated_motion), or use rrc_rrs_pin.closedloop "
            "(batched_inverse_dynamics, generalized_inertia, trajectory_inverse_dynamics, simulate)"
        )


def _workspace(mech: Mechanism, workspace: closedloop.DynamicsWorkspace | None, threads: int | None) -> closedloop.DynamicsWorkspace:
    if workspace is not None:
        if threads is not None and threads != workspace.threads:
            raise ParameterError(f"threads={threads} contradicts the workspace's {workspace.threads}; pass one of them")
        return workspace
    return closedloop.DynamicsWorkspace(mech, threads)


def _motion_of(mech: Mechanism, samples, mode: WorkingMode, what: str) -> closedloop.Motion:
    if isinstance(samples, closedloop.Motion):
        return samples
    _require_rrc_rrs(mech, what)
    return kinematics.motion(mech, samples, mode)


def driving_torques(
    mech: Mechanism,
    samples,
    mode: WorkingMode = PAPER_MODE,
    *,
    reactions: bool = False,
    threads: int | None = None,
    workspace: closedloop.DynamicsWorkspace | None = None,
) -> DrivingTorques:
    """Constrained inverse dynamics along a trajectory: tau = G^T rnea(q, v, a), batched.

    Args:
        mech: the mechanism: the 2-RRC/1-RRS (``rrc_rrs_mechanism``) for
            platform samples; any mechanism for a ``closedloop.Motion``.
        samples: platform pose, rate and acceleration at N instants
            (PoseSamples), or a motion already computed (the TreeMotion of the
            closed-form kinematics, or any ``closedloop.Motion``).
        mode: the working mode (ignored for a motion, which has one).
        reactions: also compute the minimum-norm closure reactions (closed-form
            J_c for a TreeMotion; the generic route otherwise).
        threads: threads of the batched rnea; default: every core available.
        workspace: a ``closedloop.DynamicsWorkspace`` of ``mech`` to compute in
            (keep one to save building its pools, about 0.1 ms per call).

    Returns:
        tau (N, na) [N m], and lam (N, m) if asked.

    Raises:
        ParameterError: for platform samples on a mechanism that is not the
            2-RRC/1-RRS (pass its ``closedloop.Motion`` instead).
        UnreachablePoseError, SingularConfigurationError: from the kinematics.
    """
    motion = _motion_of(mech, samples, mode, "driving_torques")
    workspace = _workspace(mech, workspace, threads)
    if reactions and isinstance(motion, kinematics.TreeMotion):
        # The closed-form J_c's square solve; a TreeMotion has no internal modes, so a needs no correction.
        generalized = workspace.rnea(motion.q, motion.v, motion.a)
        tau = np.einsum("nvj,nv->nj", motion.G, generalized)
        return DrivingTorques(tau, closure_reactions(mech, motion, generalized, tau), motion)
    inverse = closedloop.batched_inverse_dynamics(mech, motion, workspace=workspace, reactions=reactions)
    return DrivingTorques(inverse.tau, inverse.reactions, motion)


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


def generalized_inertia(
    mech: Mechanism,
    pose,
    mode: WorkingMode = PAPER_MODE,
    threads: int | None = None,
    *,
    workspace: closedloop.DynamicsWorkspace | None = None,
) -> np.ndarray:
    """J-hat = G^T M G, the inertia in theta coordinates (Eq. 25), shape (3, 3) or (N, 3, 3) [kg m^2].

    The generic ``closedloop.generalized_inertia`` on the closed-form q and G:
    M G is formed column by column as rnea(q, 0, G e_j) on a gravity-free
    copy of the model, which equals M(q) G e_j exactly and runs batched in C++.

    Args:
        mech: the 2-RRC/1-RRS mechanism (any mechanism for a ``closedloop.Motion``).
        pose: platform poses, shape (3,) or (N, 3); or a motion already
            computed (its q and G are used, nothing is re-solved).
        mode: the working mode (ignored for a motion).
        threads: threads of the batched rnea; default: every core available.
        workspace: a ``closedloop.DynamicsWorkspace`` of ``mech`` to compute in.
    """
    single = False
    if isinstance(pose, closedloop.Motion):
        motion = pose
    else:
        _require_rrc_rrs(mech, "generalized_inertia")
        single = np.asarray(pose).ndim == 1
        pose = np.atleast_2d(np.asarray(pose, dtype=float))
        q = kinematics.inverse_kinematics(mech, pose, mode).q
        G = kinematics.closed_form_velocity_basis(mech, pose, mode)
        motion = closedloop.Motion(q, np.zeros(G.shape[:2]), np.zeros(G.shape[:2]), G)
    J_hat = closedloop.generalized_inertia(mech, motion, workspace=_workspace(mech, workspace, threads))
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

    Args:
        mech: the mechanism.
        trajectory: has ``duration`` [s] and ``sample(t)``, which returns
            platform samples (the 2-RRC/1-RRS) or any mechanism's
            ``closedloop.Motion`` at the times t.
        dt: the simulation step [s].
        mode: the working mode of platform samples.
        kp, kd: PD gains on the actuated joints [N m/rad], [N m s/rad].
        duration: the tabulated span [s]; default the trajectory's.
    """
    duration = trajectory.duration if duration is None else duration
    t = np.linspace(0.0, duration, 2 * int(round(duration / dt)) + 1)
    motion = _motion_of(mech, trajectory.sample(t), mode, "computed_torque")
    tau = driving_torques(mech, motion).tau
    return TabulatedTorqueLaw(mech, t, tau, mech.actuator_angles(motion.q), motion.v[:, mech.actuated_v], kp, kd)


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
