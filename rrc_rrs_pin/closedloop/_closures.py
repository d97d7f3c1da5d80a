"""Closure kinematics from Pinocchio's own constraint models: residual, Jacobian, drift, mobility.

Each closure is a ``pin.RigidConstraintModel`` (LOCAL axes of its first
frame c1) built once at load. ``cm.calc`` gives the placements oMc1, oMc2 and
``pin.getConstraintsJacobian`` the stacked Jacobian J_local. Here they are
rotated to world axes, block by block with R1 = oMc1.rotation:

    r = p1 - p2                              (3d: a ball joint)          [m]
    r = [p1 - p2 ; log3(R1 R2^T)]            (6d: a weld)                [m, rad]
    J = diag(R1, ...) J_local,   J v = 0,    J a + Jdot v = 0

and Jdot v is the difference of the two frames' classical accelerations
at a = 0. The reaction lam conjugate to these rows is the force (3d) or
wrench (6d, force then moment) that c2's body exerts on c1's body, in world
axes at the closure point [N, N m].
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin

from ._errors import SingularConfigurationError
from ._mechanism import Mechanism

RANK_TOLERANCE = 1e-9
"""Relative singular-value threshold for the rank of a closure Jacobian [-]."""

MODE_COMPONENT_TOLERANCE = 1e-6
"""A joint takes part in an internal mode when its share of the mode exceeds this [-]."""


def _update(mech: Mechanism, data: pin.Data) -> None:
    """Closure placements oMc1, oMc2 into the scratch datas (data.oMi must be current)."""
    model = mech.model
    for cm, cd in zip(mech.constraint_models, mech._scratch):
        cm.calc(model, data, cd)


def _residual_of_placements(mech: Mechanism) -> np.ndarray:
    parts = []
    for closure, cd in zip(mech.closures, mech._scratch):
        oMc1, oMc2 = cd.oMc1, cd.oMc2
        parts.append(oMc1.translation - oMc2.translation)
        if closure.rows == 6:
            parts.append(pin.log3(oMc1.rotation @ oMc2.rotation.T))
    return np.concatenate(parts)


def closure_residual(mech: Mechanism, data: pin.Data, q: np.ndarray) -> np.ndarray:
    """Stacked closure residual r(q) in world axes, shape (m,) [m, rad]."""
    pin.forwardKinematics(mech.model, data, q)
    _update(mech, data)
    return _residual_of_placements(mech)


def _to_world(mech: Mechanism, J: np.ndarray) -> np.ndarray:
    row = 0
    for closure, cd in zip(mech.closures, mech._scratch):
        R1 = cd.oMc1.rotation
        for _ in range(closure.rows // 3):
            J[row : row + 3] = R1 @ J[row : row + 3]
            row += 3
    return J


def closure_jacobian(mech: Mechanism, data: pin.Data, q: np.ndarray, *, world: bool = True) -> np.ndarray:
    """Closure Jacobian J(q), shape (m, nv): in world axes, or in Pinocchio's LOCAL ones."""
    model = mech.model
    pin.computeJointJacobians(model, data, q)
    _update(mech, data)
    J = pin.getConstraintsJacobian(model, data, mech.constraint_models, mech._scratch)
    return _to_world(mech, J) if world else J


def residual_and_jacobian(mech: Mechanism, data: pin.Data, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(r(q), J(q)) in world axes from one kinematics pass: what a Newton step needs."""
    model = mech.model
    pin.computeJointJacobians(model, data, q)
    _update(mech, data)
    J = pin.getConstraintsJacobian(model, data, mech.constraint_models, mech._scratch)
    return _residual_of_placements(mech), _to_world(mech, J)


def _classical(data: pin.Data, joint: int, placement: pin.SE3, rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World-axes classical linear and angular acceleration of a point fixed on ``joint``."""
    if joint == 0:
        return np.zeros(3), np.zeros(3)
    v = placement.actInv(data.v[joint])
    a = placement.actInv(data.a[joint])
    linear = a.linear + pin.skew(v.angular) @ v.linear  # omega x v; np.cross costs 10x more here
    return rotation @ linear, rotation @ a.angular


def closure_drift(mech: Mechanism, data: pin.Data, q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Jdot v in world axes, shape (m,): the closure acceleration that a = 0 leaves [m/s^2, rad/s^2]."""
    model = mech.model
    pin.forwardKinematics(model, data, q, v, np.zeros(model.nv))
    _update(mech, data)
    parts = []
    for closure, cm, cd in zip(mech.closures, mech.constraint_models, mech._scratch):
        lin1, ang1 = _classical(data, cm.joint1_id, cm.joint1_placement, cd.oMc1.rotation)
        lin2, ang2 = _classical(data, cm.joint2_id, cm.joint2_placement, cd.oMc2.rotation)
        parts.append(lin1 - lin2)
        if closure.rows == 6:
            parts.append(ang1 - ang2)
    return np.concatenate(parts)


def numerical_rank(J: np.ndarray, tol: float = RANK_TOLERANCE) -> int:
    """Rank of J from its singular values, relative to the largest (at least 1)."""
    s = np.linalg.svd(J, compute_uv=False)
    return int(np.sum(s > tol * max(s[0], 1.0))) if s.size else 0


def internal_modes(mech: Mechanism, J: np.ndarray) -> np.ndarray:
    """Basis N, shape (nv, k), of the passive motions that keep every closure: J N = 0, S N = 0.

    A rod with ball joints at both ends spins freely about its axis; two
    coaxial revolutes at a cut turn the body between them. These modes are
    no singularity: the actuators simply do not move them. The basis is in
    reduced row-echelon form, so that decoupled modes come out separately.
    """
    N = actuation_bases(mech, J)[1]
    if N.shape[1]:
        N[mech.passive_v] = _row_echelon(N[mech.passive_v].T).T
    return N


def _row_echelon(A: np.ndarray) -> np.ndarray:
    """Reduced row-echelon form of a full-row-rank A (k, n), by Gauss-Jordan with partial pivoting."""
    A = A.copy()
    row = 0
    for col in range(A.shape[1]):
        if row == len(A):
            break
        pivot = row + int(np.argmax(np.abs(A[row:, col])))
        if abs(A[pivot, col]) < MODE_COMPONENT_TOLERANCE:
            continue
        A[[row, pivot]] = A[[pivot, row]]
        A[row] /= A[row, col]
        for other in range(len(A)):
            if other != row:
                A[other] -= A[other, col] * A[row]
        row += 1
    A[np.abs(A) < 1e-12] = 0.0
    return A / np.linalg.norm(A, axis=1, keepdims=True)


def actuation_bases(mech: Mechanism, J: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(G, N) from one SVD of the passive columns J_p: the velocity basis and an orthonormal internal-mode basis.

    G, shape (nv, na): J G = 0, S G = I, so that v = G theta_dot. Splitting v
    into actuated and passive parts, J_a theta_dot + J_p v_p = 0, so
    v_p = -J_p^+ J_a theta_dot: the minimum-norm choice, which leaves the
    internal modes N, shape (nv, k) (the null space of J_p), at rest.
    J may also be N stacked Jacobians (N, m, nv): then G is (N, nv, na) and
    N (N, nv, k), which needs the same rank at every sample.

    Raises:
        SingularConfigurationError: when J_a theta_dot is not in the range of
            J_p for some theta_dot: the closures lock the actuators here (the
            actuators are not independent, e.g. a four-bar driven at a dead point);
            or, for stacked J, when the rank changes between samples.
    """
    single = J.ndim == 2
    Js = J[None] if single else J
    J_a, J_p = Js[:, :, mech.actuated_v], Js[:, :, mech.passive_v]
    U, s, Vt = np.linalg.svd(J_p, full_matrices=True)
    largest = np.maximum(s[:, :1], 1.0) if s.shape[1] else np.ones((len(Js), 1))
    ranks = np.sum(s > RANK_TOLERANCE * largest, axis=1)
    if np.any(ranks != ranks[0]):
        k = int(np.argmax(ranks != ranks[0]))
        raise SingularConfigurationError(
            f"the closure rank changes from {ranks[0]} to {ranks[k]} at sample {k}: the motion passes a singularity"
        )
    rank = int(ranks[0]) if len(ranks) else 0
    U_r = U[:, :, :rank]
    reach = np.swapaxes(U_r, 1, 2) @ J_a  # (n, rank, na)
    locked = np.abs(J_a - U_r @ reach).max(axis=(1, 2), initial=0.0)
    scale = np.maximum(np.abs(Js).max(axis=(1, 2), initial=0.0), 1.0)
    if np.any(locked > 1e-8 * scale):
        k = int(np.argmax(locked > 1e-8 * scale))
        where = "" if single else f" (sample {k})"
        raise SingularConfigurationError(
            f"the closures lock the actuators here{where}: the actuated columns leave a residual of "
            f"{locked[k]:.3g} outside the passive joints' reach (the actuators are not independent)"
        )
    n, nv, na = len(Js), mech.model.nv, len(mech.actuated_v)
    G = np.zeros((n, nv, na))
    G[:, mech.actuated_v, :] = np.eye(na)
    G[:, mech.passive_v, :] = -np.swapaxes(Vt[:, :rank], 1, 2) @ (reach / s[:, :rank, None])
    N = np.zeros((n, nv, len(mech.passive_v) - rank))
    N[:, mech.passive_v, :] = np.swapaxes(Vt[:, rank:], 1, 2)
    return (G[0], N[0]) if single else (G, N)


def velocity_basis(mech: Mechanism, J: np.ndarray) -> np.ndarray:
    """G, shape (nv, na), with J G = 0 and S G = I: see :func:`actuation_bases`."""
    return actuation_bases(mech, J)[0]


@dataclasses.dataclass(frozen=True)
class MobilityReport:
    """What a closed mechanism is at one assembled configuration.

    Attributes:
        nq, nv: the tree's configuration and velocity sizes.
        rows: closure rows m.
        rank: rank of the closure Jacobian.
        actuated: the actuated joints.
        internal: for each internal mode, the joints it moves (see
            :func:`internal_modes`).
    """

    nq: int
    nv: int
    rows: int
    rank: int
    actuated: tuple[str, ...] = ()
    internal: tuple[tuple[str, ...], ...] = ()

    @property
    def mobility(self) -> int:
        """nv - rank: the mechanism's degrees of freedom, internal modes included."""
        return self.nv - self.rank

    def __str__(self) -> str:
        text = (
            f"nq = {self.nq}, nv = {self.nv}; {self.rows} closure rows of rank {self.rank} "
            f"({self.rows - self.rank} redundant), so mobility {self.mobility}"
        )
        if self.internal:
            modes = "; ".join(", ".join(joints) for joints in self.internal)
            text += f" = {len(self.actuated)} actuated + {len(self.internal)} internal mode(s) ({modes})"
        return text


def mobility_report(mech: Mechanism, q: np.ndarray) -> MobilityReport:
    """nq, nv, closure rows, their rank, the mobility and the internal modes at an assembled q."""
    J = closure_jacobian(mech, mech.create_data(), q)
    N = internal_modes(mech, J)
    owners = [""] * mech.model.nv  # the joint name of each velocity index
    for jid in range(1, mech.model.njoints):
        joint = mech.model.joints[jid]
        owners[joint.idx_v : joint.idx_v + joint.nv] = [mech.model.names[jid]] * joint.nv
    internal = []
    for mode in N.T:
        share = np.abs(mode) / np.abs(mode).max()
        joints = tuple(dict.fromkeys(owners[i] for i in np.flatnonzero(share > MODE_COMPONENT_TOLERANCE)))
        internal.append(joints)
    return MobilityReport(mech.model.nq, mech.model.nv, J.shape[0], numerical_rank(J), mech.actuated, tuple(internal))
