"""Closure kinematics: residual, Jacobian, drift, mobility.

Each closure is a ``pin.RigidConstraintModel`` built once at load (LOCAL
axes of its first frame c1; lcaba and constraintDynamics take it as it is).
Here only its frames are used: ``cm.calc`` gives the placements oMc1 and
oMc2, with positions p1, p2 and rotations R1, R2 in world axes, and the
residual is

    r = p1 - p2                              (3d: a ball joint)          [m]
    r = [p1 - p2 ; log3(R1 R2^T)]            (6d: a weld)                [m, rad]

Its rows are the exact time derivative of this r, everywhere (not only on
the closures): with J_i the LOCAL_WORLD_ALIGNED frame Jacobian of c_i
(linear rows: the point's world velocity; angular rows: the body's world
angular velocity w_i), E = R1 R2^T and xi = E^T w1 - w2 (E's rate in its
own axes, E_dot = E [xi]),

    d(p1 - p2)/dt = (J1_lin - J2_lin) v,
    d log3(E)/dt  = Jlog3(E) xi = Jlog3(E) (E^T J1_ang - J2_ang) v,

and the drift Jdot v is r's second derivative at a = 0: the difference of
the two points' classical accelerations, and for a weld
Jlog3(E) xi_dot + (d Jlog3(E)/dt) xi. On the closures (E = I) the rows
reduce to J1 - J2; a rotation of Pinocchio's LOCAL constraint Jacobian,
used before, agrees there but is off by the order of the residual at the
states an integrator's stages visit. The reaction lam conjugate to these
rows is the force (3d) or wrench (6d, force then moment) that c2's body
exerts on c1's body, in world axes at the closure point [N, N m].

The partial kinds (hinge, cylinder, planar, distance) take their rows from
``_partial`` on the same placements and frame Jacobians.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pinocchio as pin

from . import _partial
from ._errors import ParameterError, SingularConfigurationError
from ._mechanism import Mechanism, MechanismData
from ._spec import Closure

RANK_TOLERANCE = 1e-9
"""Relative singular-value threshold for the rank of a closure Jacobian [-]."""

MODE_COMPONENT_TOLERANCE = 1e-6
"""A joint takes part in an internal mode when its share of the mode exceeds this [-]."""


def _items(mech: Mechanism, data: pin.Data) -> tuple[tuple[Closure, pin.RigidConstraintModel, pin.RigidConstraintData], ...]:
    """(closure, constraint model, constraint data) of each closure, from the mechanism's own data.

    A plain ``pin.Data`` (not made by ``mech.create_data()``) gets fresh
    constraint datas: correct, only slower.
    """
    if isinstance(data, MechanismData) and data.mechanism is mech:
        return data.closure_items
    return tuple(zip(mech.closures, list(mech.constraint_models), list(mech.create_constraint_datas())))


def _update(mech: Mechanism, data: pin.Data) -> tuple:
    """Closure placements oMc1, oMc2 into the constraint datas (data.oMi must be current); returns the items."""
    model = mech.model
    items = _items(mech, data)
    for _, cm, cd in items:
        cm.calc(model, data, cd)
    return items


def _residual_of_placements(items: tuple) -> np.ndarray:
    """r from the placements ``_update`` left in the constraint datas."""
    parts = []
    for closure, _, cd in items:
        oMc1, oMc2 = cd.oMc1, cd.oMc2
        if closure.partial:
            parts.append(_partial.residual(closure, oMc1, oMc2))
            continue
        parts.append(oMc1.translation - oMc2.translation)
        if closure.rows == 6:
            parts.append(pin.log3(oMc1.rotation @ oMc2.rotation.T))
    return np.concatenate(parts)


def closure_residual(mech: Mechanism, data: pin.Data, q: np.ndarray) -> np.ndarray:
    """Stacked closure residual r(q) in world axes, shape (m,) [m, rad]."""
    pin.forwardKinematics(mech.model, data, q)
    return _residual_of_placements(_update(mech, data))


def _log3_coefficients(theta: float) -> tuple[float, float]:
    """(beta, beta'/theta) of Jlog3 = I + [r]/2 + beta [r]^2, theta = |r| [rad].

    beta = 1/theta^2 - cot(theta/2)/(2 theta); both closed forms cancel
    badly at small theta, where their Taylor series are used instead.
    """
    if theta < 1e-2:
        t2 = theta * theta
        return 1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0, 1.0 / 360.0 + t2 / 7560.0
    half = 0.5 * theta
    cot = math.cos(half) / math.sin(half)
    beta = 1.0 / theta**2 - cot / (2.0 * theta)
    beta_prime = -2.0 / theta**3 + cot / (2.0 * theta**2) + 1.0 / (4.0 * theta * math.sin(half) ** 2)
    return beta, beta_prime / theta


def _jlog3(r: np.ndarray) -> np.ndarray:
    """Jlog3 at log3(E) = r: d log3(E exp([dx])) / d dx at dx = 0 (Pinocchio's pin.Jlog3)."""
    R = pin.skew(r)
    return np.eye(3) + 0.5 * R + _log3_coefficients(float(np.linalg.norm(r)))[0] * (R @ R)


def _jlog3_rate(r: np.ndarray, r_dot: np.ndarray) -> np.ndarray:
    """d Jlog3(r(t)) / dt, from Jlog3 = I + [r]/2 + beta(|r|) [r]^2."""
    R, R_dot = pin.skew(r), pin.skew(r_dot)
    beta, beta_prime_over_theta = _log3_coefficients(float(np.linalg.norm(r)))
    return 0.5 * R_dot + beta_prime_over_theta * float(r @ r_dot) * (R @ R) + beta * (R_dot @ R + R @ R_dot)


def _frame_jacobian(model: pin.Model, data: pin.Data, joint: int, placement: pin.SE3) -> np.ndarray:
    """LOCAL_WORLD_ALIGNED Jacobian (6, nv) of a frame fixed on ``joint`` (data's joint Jacobians current)."""
    if joint == 0:
        return np.zeros((6, model.nv))
    return pin.getFrameJacobian(model, data, joint, placement, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)


def _rows(mech: Mechanism, data: pin.Data, items: tuple) -> np.ndarray:
    """The exact derivative of the residual (module docstring), from current joint Jacobians and placements."""
    model = mech.model
    blocks = []
    for closure, cm, cd in items:
        J1 = _frame_jacobian(model, data, cm.joint1_id, cm.joint1_placement)
        J2 = _frame_jacobian(model, data, cm.joint2_id, cm.joint2_placement)
        if closure.partial:
            blocks.append(_partial.jacobian(closure, cd.oMc1, cd.oMc2, J1, J2))
            continue
        blocks.append(J1[:3] - J2[:3])
        if closure.rows == 6:
            E = cd.oMc1.rotation @ cd.oMc2.rotation.T
            blocks.append(_jlog3(pin.log3(E)) @ (E.T @ J1[3:] - J2[3:]))
    return np.vstack(blocks)


def closure_jacobian(mech: Mechanism, data: pin.Data, q: np.ndarray, *, world: bool = True) -> np.ndarray:
    """Closure Jacobian J(q) = dr/dq, shape (m, nv), in world axes (module docstring).

    With ``world=False``: Pinocchio's own constraint Jacobian, in the LOCAL
    axes of each closure's first frame; it is r's derivative only on the
    closures, up to a rotation.
    """
    model = mech.model
    pin.computeJointJacobians(model, data, q)
    items = _update(mech, data)
    if not world:
        if any(closure.partial for closure in mech.closures):
            raise ParameterError("a partial closure (hinge, cylinder, planar, distance) has no Pinocchio constraint Jacobian: use world=True")
        cdatas = pin.StdVec_RigidConstraintData([cd for _, _, cd in items])
        return pin.getConstraintsJacobian(model, data, mech.constraint_models, cdatas)
    return _rows(mech, data, items)


def residual_and_jacobian(mech: Mechanism, data: pin.Data, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(r(q), J(q)) in world axes from one kinematics pass: what a Newton step needs."""
    pin.computeJointJacobians(mech.model, data, q)
    items = _update(mech, data)
    return _residual_of_placements(items), _rows(mech, data, items)


def _frame_motion(model: pin.Model, data: pin.Data, joint: int, placement: pin.SE3) -> tuple[np.ndarray, ...]:
    """World-axes (point velocity, angular velocity, classical linear acceleration, angular acceleration) of a frame on ``joint``."""
    if joint == 0:
        return np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3)
    a = pin.getFrameClassicalAcceleration(model, data, joint, placement, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    v = pin.getFrameVelocity(model, data, joint, placement, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    return v.linear, v.angular, a.linear, a.angular


def closure_drift(mech: Mechanism, data: pin.Data, q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Jdot v in world axes, shape (m,): r's second time derivative at a = 0 [m/s^2, rad/s^2].

    For a weld, with E = R1 R2^T, xi = E^T w1 - w2 and r = log3(E):
    r_ddot = Jlog3(E) xi_dot + (d Jlog3/dt) xi, where
    xi_dot = -[xi] E^T w1 + E^T alpha1 - alpha2 and alpha_i are the
    angular accelerations at a = 0.
    """
    model = mech.model
    pin.forwardKinematics(model, data, q, v, np.zeros(model.nv))
    parts = []
    for closure, cm, cd in _update(mech, data):
        motion1 = _frame_motion(model, data, cm.joint1_id, cm.joint1_placement)
        motion2 = _frame_motion(model, data, cm.joint2_id, cm.joint2_placement)
        if closure.partial:
            parts.append(_partial.drift(closure, cd.oMc1, cd.oMc2, motion1, motion2))
            continue
        _, w1, lin1, alpha1 = motion1
        _, w2, lin2, alpha2 = motion2
        parts.append(lin1 - lin2)
        if closure.rows == 6:
            E = cd.oMc1.rotation @ cd.oMc2.rotation.T
            r = pin.log3(E)
            Jlog = _jlog3(r)
            xi = E.T @ w1 - w2
            xi_dot = -pin.skew(xi) @ (E.T @ w1) + E.T @ alpha1 - alpha2
            parts.append(Jlog @ xi_dot + _jlog3_rate(r, Jlog @ xi) @ xi)
    return np.concatenate(parts)


def numerical_rank(J: np.ndarray, tol: float = RANK_TOLERANCE) -> int:
    """Rank of J from its singular values, relative to the largest (at least 1)."""
    return rank_of_singular_values(np.linalg.svd(J, compute_uv=False), tol)


def rank_of_singular_values(s: np.ndarray, tol: float = RANK_TOLERANCE) -> int:
    """The number of singular values ``s`` (descending) above tol relative to max(s[0], 1): :func:`numerical_rank` of an SVD already made."""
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
    if mech.base_joint is not None and not np.isin(mech.base_v, mech.actuated_v).all():
        raise ParameterError(
            f"'{mech.base_joint}' is a floating base: its 6 motions are neither actuated nor internal modes here; "
            "use closedloop.base_prescribed(mech) for this route (and assemble_floating, floating_inverse_dynamics)"
        )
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


def velocity_owners(model: pin.Model) -> list[str]:
    """The joint name of each velocity index, length nv."""
    owners = [""] * model.nv
    for jid in range(1, model.njoints):
        joint = model.joints[jid]
        owners[joint.idx_v : joint.idx_v + joint.nv] = [model.names[jid]] * joint.nv
    return owners


def mobility_report(mech: Mechanism, q: np.ndarray) -> MobilityReport:
    """nq, nv, closure rows, their rank, the mobility and the internal modes at an assembled q."""
    J = closure_jacobian(mech, mech.create_data(), q)
    N = internal_modes(mech, J)
    owners = velocity_owners(mech.model)
    internal = []
    for mode in N.T:
        share = np.abs(mode) / np.abs(mode).max()
        joints = tuple(dict.fromkeys(owners[i] for i in np.flatnonzero(share > MODE_COMPONENT_TOLERANCE)))
        internal.append(joints)
    return MobilityReport(mech.model.nq, mech.model.nv, J.shape[0], numerical_rank(J), mech.actuated, tuple(internal))
