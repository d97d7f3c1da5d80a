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
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin

from ._assembly import assemble, consistent_acceleration, project_configuration
from ._guards import require_consistent_state
from ._closures import actuation_bases, closure_drift, closure_jacobian, velocity_basis
from ._errors import ClosureError, ParameterError
from ._mechanism import Mechanism

CONSISTENCY_TOLERANCE = 1e-7
"""|J v| and |J a + Jdot v| allowed, relative to the size of their terms [-]."""


@dataclasses.dataclass(frozen=True)
class InverseDynamics:
    """Actuator torques of one state, or of N stacked states.

    Attributes:
        tau: actuator torques, shape (na,) or (N, na) [N m or N].
        reactions: minimum-norm closure reactions lam, shape (m,) or (N, m),
            in world axes (see ``_closures``) [N, N m].
        a: the tree acceleration used: the given one, corrected along the
            internal modes, shape (nv,) or (N, nv).
        internal_modes: how many internal modes the state has (see ``mobility_report``).
    """

    tau: np.ndarray
    reactions: np.ndarray
    a: np.ndarray
    internal_modes: int


def _check_state(mech: Mechanism, q, v, a) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    model = mech.model
    q, v, a = (np.asarray(x, dtype=float) for x in (q, v, a))
    single = q.ndim == 1
    q, v, a = np.atleast_2d(q), np.atleast_2d(v), np.atleast_2d(a)
    if q.shape[1:] != (model.nq,) or v.shape[1:] != (model.nv,) or a.shape[1:] != (model.nv,) or not len(q) == len(v) == len(a):
        raise ParameterError(
            f"q, v, a must have shapes (nq,), (nv,), (nv,) = ({model.nq},), ({model.nv},), ({model.nv},), or those "
            f"stacked over the same N samples; got {q.shape}, {v.shape}, {a.shape}"
        )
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
            upper = pin.crba(model, data, q[k])
            M[k] = np.triu(upper) + np.triu(upper, 1).T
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


@dataclasses.dataclass(frozen=True)
class TrajectoryInverseDynamics:
    """Inverse dynamics along an actuator trajectory.

    Attributes:
        q, v, a: the tree's motion, shape (N, nq), (N, nv), (N, nv).
        tau: actuator torques, shape (N, na) [N m or N].
        reactions: minimum-norm closure reactions, shape (N, m).
        residual: the largest assembly residual along the samples [m, rad].
    """

    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    tau: np.ndarray
    reactions: np.ndarray
    residual: float


def trajectory_inverse_dynamics(mech: Mechanism, theta, theta_dot, theta_ddot, q_guess=None) -> TrajectoryInverseDynamics:
    """Inverse dynamics of any mechanism along theta(t), given theta_dot and theta_ddot.

    Each sample is assembled by damped Newton from the previous one (the first
    from ``q_guess``), so the motion stays on one assembly branch; then
    v = G theta_dot and a = G theta_ddot + a_0 follow from the closures, with
    the internal modes at rest in v (their accelerations come from their own
    dynamics, see :func:`inverse_dynamics`).

    Args:
        mech: the mechanism.
        theta, theta_dot, theta_ddot: actuator positions, rates and
            accelerations, shape (N, na) each.
        q_guess: a configuration near the first sample's assembly, shape (nq,).

    Raises:
        ParameterError: on wrong shapes.
        ClosureError: when a sample does not assemble (the message gives its index).
    """
    theta, theta_dot, theta_ddot = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (theta, theta_dot, theta_ddot))
    na = len(mech.actuated)
    if not theta.shape == theta_dot.shape == theta_ddot.shape or theta.shape[1] != na:
        raise ParameterError(f"theta, theta_dot and theta_ddot must all have shape (N, {na}); got {theta.shape}, {theta_dot.shape}, {theta_ddot.shape}")
    model, data = mech.model, mech.create_data()
    Q, V, A = np.empty((len(theta), model.nq)), np.empty((len(theta), model.nv)), np.empty((len(theta), model.nv))
    worst = 0.0
    previous = q_guess
    for k, (th, thd, thdd) in enumerate(zip(theta, theta_dot, theta_ddot)):
        try:
            if k == 0:
                assembly = assemble(mech, th, previous)
            else:
                start = previous.copy()
                start[mech.actuated_q] = th
                assembly = project_configuration(mech, start, fixed_v=mech.actuated_v, data=data)
        except ClosureError as error:
            raise ClosureError(f"sample {k} (theta = {np.round(th, 6).tolist()}): {error}", residual=error.residual, tolerance=error.tolerance) from None
        q = assembly.q
        worst = max(worst, assembly.residual)
        J = closure_jacobian(mech, data, q)
        v = velocity_basis(mech, J) @ thd
        Q[k], V[k], A[k] = q, v, consistent_acceleration(mech, data, q, v, thdd)
        previous = q
    inverse = inverse_dynamics(mech, Q, V, A)
    return TrajectoryInverseDynamics(Q, V, inverse.a, inverse.tau, inverse.reactions, worst)
