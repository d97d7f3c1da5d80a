"""Constrained inverse dynamics: the actuator torques that produce a consistent motion.

Equations of motion of the tree with its closures (rows J, world axes):

    M(q) a + h(q, v) = S^T tau + J^T lam,    J v = 0,    J a + Jdot v = 0.

Pinocchio has no closed-loop actuated inverse dynamics (its issue #2356).
With v = G theta_dot (J G = 0, S G = I, see ``velocity_basis``),
premultiplying by G^T removes lam: tau = G^T rnea(q, v, a). lam then solves
J^T lam = rnea - S^T tau; it is unique only when the rows are independent,
and the minimum-norm one is reported.

Internal modes N (J N = 0, S N = 0: a rod spinning between two ball joints)
are driven by no actuator, so their acceleration is not the caller's to
choose: N^T (M a + h) = 0 fixes it. The given a is corrected along N to
satisfy this before the torques are formed, and the corrected a is returned.

Two routes compute this:

- :func:`inverse_dynamics` from bare states (q, v, a): a closure Jacobian,
  an SVD and a pseudo-inverse per sample; it needs nothing but the state.
- :func:`batched_inverse_dynamics` along a :class:`~._motion.Motion`, which
  already holds G and N: one batched rnea (``_batched``) and stacked solves,
  about one bare rnea per sample. The reactions then solve the passive rows
  J_p^T lam = rnea_p (the actuated rows hold by construction of tau) as
  lam = J_p A^-1 rnea_p with A = J_p^T J_p + N_p N_p^T, the minimum-norm
  solution (see ``passive_normal_matrix``).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin

from ._guards import require_consistent_state
from ._batched import DynamicsWorkspace, _mode_inertia, _workspace_for
from ._closures import actuation_bases, closure_drift, closure_jacobian
from ._errors import ParameterError, SingularConfigurationError
from ._forward import dense_inertia
from ._mechanism import Mechanism
from ._motion import Motion, actuated_motion, mode_solve, passive_normal_matrix

CONSISTENCY_TOLERANCE = 1e-7
"""|J v| and |J a + Jdot v| allowed, relative to the size of their terms [-]."""

REACTION_TOLERANCE = 1e-8
"""|J_p^T lam - rnea_p| allowed, relative to rnea_p: far above round-off, far below a missing mode's error [-]."""


@dataclasses.dataclass(frozen=True)
class InverseDynamics:
    """Actuator torques of one state, or of N stacked states.

    Attributes:
        tau: actuator torques, shape (na,) or (N, na) [N m or N].
        reactions: minimum-norm closure reactions lam, shape (m,) or (N, m),
            in world axes (see ``_closures``) [N, N m]; None when not asked for.
        a: the tree acceleration used: the given one, corrected along the
            internal modes, shape (nv,) or (N, nv).
        internal_modes: how many internal modes the state has (see ``mobility_report``).
    """

    tau: np.ndarray
    reactions: np.ndarray | None
    a: np.ndarray
    internal_modes: int


def _check_state(mech: Mechanism, q, v, a) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    model = mech.model
    try:
        q, v, a = (np.asarray(x, dtype=float) for x in (q, v, a))
    except (TypeError, ValueError):
        raise ParameterError(f"q, v and a must be arrays of numbers, got {type(q).__name__}, {type(v).__name__}, {type(a).__name__}") from None
    single = q.ndim == 1
    q, v, a = np.atleast_2d(q), np.atleast_2d(v), np.atleast_2d(a)
    if q.shape[1:] != (model.nq,) or v.shape[1:] != (model.nv,) or a.shape[1:] != (model.nv,) or not len(q) == len(v) == len(a):
        raise ParameterError(
            f"q, v, a must have shapes (nq,), (nv,), (nv,) = ({model.nq},), ({model.nv},), ({model.nv},), or those "
            f"stacked over the same N samples; got {q.shape}, {v.shape}, {a.shape}"
        )
    if len(q) == 0:
        raise ParameterError("q, v and a hold no sample: give at least one")
    if not (np.isfinite(q).all() and np.isfinite(v).all() and np.isfinite(a).all()):
        raise ParameterError("q, v or a contains NaN or infinity")
    return q, v, a, single


def _check_consistency(J: np.ndarray, v: np.ndarray, a: np.ndarray, drift: np.ndarray) -> None:
    """ParameterError naming the first sample whose v or a leaves the closures (J (n, m, nv), v, a (n, nv))."""
    absolute = np.abs(J)
    for name, value, terms in (
        ("J v", np.einsum("nmv,nv->nm", J, v), np.einsum("nmv,nv->nm", absolute, np.abs(v))),
        ("J a + Jdot v", np.einsum("nmv,nv->nm", J, a) + drift, np.einsum("nmv,nv->nm", absolute, np.abs(a)) + np.abs(drift)),
    ):
        worst = np.abs(value).max(axis=1, initial=0.0)
        bad = worst > CONSISTENCY_TOLERANCE * np.maximum(1.0, terms.max(axis=1, initial=0.0))
        if np.any(bad):
            k = int(np.argmax(bad))
            where = f" at sample {k}" if len(J) > 1 else ""
            raise ParameterError(
                f"the state{where} is not consistent with the closures: |{name}| = {worst[k]:.3g}; build v and a with "
                "closedloop.consistent_velocity/consistent_acceleration or trajectory_inverse_dynamics"
            )


def inverse_dynamics(mech: Mechanism, q, v, a) -> InverseDynamics:
    """Actuator torques tau for a consistent motion (q, v, a), of one state or N stacked states.

    Pinocchio computes J, Jdot v and rnea sample by sample; the linear algebra
    then runs on the stacked arrays at once.

    Args:
        mech: the mechanism.
        q: configurations on the closures, shape (nq,) or (N, nq).
        v: velocities with J v = 0, shape (nv,) or (N, nv).
        a: accelerations with J a + Jdot v = 0, shape (nv,) or (N, nv); their
            internal-mode part is replaced by the one the dynamics dictates.

    Returns:
        tau (na,) or (N, na) [N m], the reactions, the a used and the
        number of internal modes.

    Raises:
        ParameterError: on wrong shapes, non-finite values, or a state that
            violates the closures.
        SingularConfigurationError: when the closures lock the actuators, or
            the closure rank changes along the samples.
    """
    q, v, a, single = _check_state(mech, q, v, a)
    require_consistent_state(mech, q, what="inverse_dynamics")  # v and a: _check_consistency below
    model, data = mech.model, mech.create_data()
    n, m, nv = len(q), mech.constraint_rows, model.nv
    J, drift, generalized = np.empty((n, m, nv)), np.empty((n, m)), np.empty((n, nv))
    for k in range(n):
        J[k] = closure_jacobian(mech, data, q[k])
        drift[k] = closure_drift(mech, data, q[k], v[k])
        generalized[k] = pin.rnea(model, data, q[k], v[k], a[k])
    _check_consistency(J, v, a, drift)
    G, N = actuation_bases(mech, J)
    if N.shape[2]:
        M = np.empty((n, nv, nv))
        for k in range(n):
            M[k] = dense_inertia(model, data, q[k])
        MN = M @ N
        N_T = np.swapaxes(N, 1, 2)
        delta = -np.linalg.pinv(N_T @ MN, rcond=1e-12) @ (N_T @ generalized[..., None])
        a = a + (N @ delta)[..., 0]
        generalized = generalized + (MN @ delta)[..., 0]
    tau = np.einsum("nvj,nv->nj", G, generalized)
    residual = generalized.copy()
    residual[:, mech.actuated_v] -= tau
    # The minimum-norm reactions, with lstsq's own cut-off for the redundant rows.
    lam = (np.linalg.pinv(np.swapaxes(J, 1, 2), rcond=np.finfo(float).eps * max(m, nv)) @ residual[..., None])[..., 0]
    modes = N.shape[2]
    return InverseDynamics(tau[0], lam[0], a[0], modes) if single else InverseDynamics(tau, lam, a, modes)


def batched_inverse_dynamics(
    mech: Mechanism, motion: Motion, *, workspace: DynamicsWorkspace | None = None, reactions: bool = False
) -> InverseDynamics:
    """Driving torques (and closure reactions) of any mechanism along a Motion, batched.

    Args:
        mech: the mechanism.
        motion: its motion at N samples (``actuated_motion``, or a closed form
            such as the 2-RRC/1-RRS's ``TreeMotion``). With internal modes
            not yet resolved (``modes_resolved``), a is corrected along
            them first, at k batched rnea columns per sample.
        workspace: the pools to compute in (default: built for this call; keep
            one to save its 0.1 ms).
        reactions: also compute the minimum-norm closure reactions (needs the
            closure Jacobians: the motion's own, or one per sample here).

    Returns:
        tau (N, na) [N m or N]; reactions (N, m) [N, N m] or None; the a used
        (corrected along the internal modes); the number of internal modes.

    Raises:
        ParameterError: when the motion or workspace does not fit the mechanism.
        SingularConfigurationError: when an internal mode carries no inertia,
            or (reactions) the motion leaves out internal modes.
    """
    workspace = _workspace_for(mech, motion, workspace)
    a = motion.a
    generalized = workspace.rnea(motion.q, motion.v, a)
    if motion.internal_modes and not motion.modes_resolved:
        MN, NMN = _mode_inertia(workspace, motion)
        delta = -mode_solve(NMN, np.einsum("nvk,nv->nk", motion.modes, generalized)[..., None])[..., 0]
        a = a + np.einsum("nvk,nk->nv", motion.modes, delta)
        generalized = generalized + np.einsum("nvk,nk->nv", MN, delta)
    tau = np.einsum("nvj,nv->nj", motion.G, generalized)
    lam = _reactions(mech, motion, generalized) if reactions else None
    return InverseDynamics(tau, lam, a, motion.internal_modes)


def _reactions(mech: Mechanism, motion: Motion, generalized: np.ndarray) -> np.ndarray:
    """Minimum-norm closure reactions at N samples, shape (N, m) [N, N m].

    The passive rows of the tree's equations, J_p^T lam = rnea_p, fix lam;
    the actuated rows then hold by construction of tau = G^T rnea. The
    minimum-norm solution is lam = J_p x with x the minimum-norm solution of
    J_p^T J_p x = rnea_p, one stacked solve (see ``passive_normal_matrix``).

    Args:
        mech: the mechanism.
        motion: the samples (their J is used, or computed here per sample).
        generalized: rnea(q, v, a) with a corrected along the internal modes,
            shape (N, nv).
    """
    J = motion.J
    if J is None:
        data = mech.create_data()
        J = np.array([closure_jacobian(mech, data, q) for q in motion.q])
    J_p, A = passive_normal_matrix(mech, J, motion.modes)
    passive = generalized[:, mech.passive_v]
    try:
        lam = (J_p @ np.linalg.solve(A, passive[..., None]))[..., 0]
    except np.linalg.LinAlgError:
        lam = np.full(J.shape[:2], np.nan)
    # The passive rows must balance; they do not when A was singular (the motion left out internal modes).
    unbalanced = np.abs(np.einsum("nmp,nm->np", J_p, lam) - passive).max(axis=1)
    scale = np.maximum(np.abs(passive).max(axis=1), np.finfo(float).tiny)
    if not np.all(unbalanced <= REACTION_TOLERANCE * scale):
        k = int(np.argmax(~(unbalanced <= REACTION_TOLERANCE * scale)))
        raise SingularConfigurationError(
            f"the closure reactions do not balance the passive joints at sample {k} (off by {unbalanced[k]:.3g}): the "
            f"motion lists {motion.internal_modes} internal modes but the closures leave more; give the Motion every "
            "internal mode (actuated_motion does), or the sample is singular"
        )
    return lam


@dataclasses.dataclass(frozen=True)
class TrajectoryInverseDynamics:
    """Inverse dynamics along an actuator trajectory.

    Attributes:
        q, v, a: the tree's motion, shape (N, nq), (N, nv), (N, nv); a is
            corrected along the internal modes.
        tau: actuator torques, shape (N, na) [N m or N].
        reactions: minimum-norm closure reactions, shape (N, m).
        residual: the largest assembly residual along the samples [m, rad].
        motion: the Motion it was computed on (G, internal modes, closure Jacobians).
    """

    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    tau: np.ndarray
    reactions: np.ndarray
    residual: float
    motion: Motion


def trajectory_inverse_dynamics(
    mech: Mechanism, theta, theta_dot, theta_ddot, q_guess=None, *, workspace: DynamicsWorkspace | None = None
) -> TrajectoryInverseDynamics:
    """Inverse dynamics of any mechanism along theta(t), given theta_dot and theta_ddot.

    :func:`~._motion.actuated_motion` assembles each sample from the previous
    one (the first from ``q_guess``), so the motion stays on one assembly
    branch, and forms v and a with one factorisation per sample; then
    :func:`batched_inverse_dynamics` gives the torques and reactions in one
    batched pass.

    Args:
        mech: the mechanism.
        theta, theta_dot, theta_ddot: actuator positions, rates and
            accelerations, shape (N, na) each.
        q_guess: a configuration near the first sample's assembly, shape (nq,).
        workspace: the pools to compute in (default: built for this call).

    Raises:
        ParameterError: on wrong shapes.
        ClosureError: when a sample does not assemble (the message gives its index).
        SingularConfigurationError: at a singularity along the samples.
    """
    motion = actuated_motion(mech, theta, theta_dot, theta_ddot, q_guess=q_guess)
    inverse = batched_inverse_dynamics(mech, motion, workspace=workspace, reactions=True)
    return TrajectoryInverseDynamics(motion.q, motion.v, inverse.a, inverse.tau, inverse.reactions, motion.residual, motion)


