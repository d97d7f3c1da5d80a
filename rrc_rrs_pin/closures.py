"""Generic loop-closure kinematics: residual, Jacobian, drift, rank, projection.

Every closure pairs two frames f1, f2 of the tree. In world-aligned axes
(Pinocchio's LOCAL_WORLD_ALIGNED) its residual is

    r = p1 - p2                              (3d: a spherical joint)
    r = [p1 - p2 ; log3(R1 R2^T)]            (6d: a weld)

so that, on the closure, J_c = J1 - J2 (the rows of the frames' Jacobians),
J_c v = 0 and J_c a + Jdot_c v = 0, with Jdot_c v the difference of the two
frames' classical accelerations at a = 0.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin

from .errors import ClosureError, SingularConfigurationError
from .model import Mechanism

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

RANK_TOLERANCE = 1e-9
"""Relative singular-value threshold for the rank of a closure Jacobian."""


def closure_residual(mech: Mechanism, data: pin.Data, q: np.ndarray) -> np.ndarray:
    """Stacked closure residual r(q), shape (m,) [m, rad]."""
    pin.framesForwardKinematics(mech.model, data, q)
    parts = []
    for closure, (f1, f2) in zip(mech.closures, mech.frame_pairs):
        oMf1, oMf2 = data.oMf[f1], data.oMf[f2]
        parts.append(oMf1.translation - oMf2.translation)
        if closure.rows == 6:
            parts.append(pin.log3(oMf1.rotation @ oMf2.rotation.T))
    return np.concatenate(parts)


def closure_jacobian(mech: Mechanism, data: pin.Data, q: np.ndarray) -> np.ndarray:
    """Closure Jacobian J_c(q) = J1 - J2 in world-aligned axes, shape (m, nv)."""
    model = mech.model
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    rows = []
    for closure, (f1, f2) in zip(mech.closures, mech.frame_pairs):
        J = pin.getFrameJacobian(model, data, f1, LWA) - pin.getFrameJacobian(model, data, f2, LWA)
        rows.append(J[: closure.rows])
    return np.vstack(rows)


def closure_drift(mech: Mechanism, data: pin.Data, q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Jdot_c v, shape (m,): the closure acceleration that a = 0 would leave [m/s^2, rad/s^2]."""
    model = mech.model
    pin.forwardKinematics(model, data, q, v, np.zeros(model.nv))
    pin.updateFramePlacements(model, data)
    parts = []
    for closure, (f1, f2) in zip(mech.closures, mech.frame_pairs):
        a1 = pin.getFrameClassicalAcceleration(model, data, f1, LWA)
        a2 = pin.getFrameClassicalAcceleration(model, data, f2, LWA)
        parts.append(a1.linear - a2.linear)
        if closure.rows == 6:
            parts.append(a1.angular - a2.angular)
    return np.concatenate(parts)


def numerical_rank(J: np.ndarray, tol: float = RANK_TOLERANCE) -> int:
    """Rank of J from its singular values, relative to the largest."""
    s = np.linalg.svd(J, compute_uv=False)
    return int(np.sum(s > tol * max(s[0], 1.0))) if s.size else 0


def velocity_basis(mech: Mechanism, J_c: np.ndarray) -> np.ndarray:
    """G, shape (nv, na), with J_c G = 0 and S G = I, so that v = G theta_dot.

    Splitting v into actuated and passive parts, J_a theta_dot + J_p v_p = 0,
    so v_p = -J_p^+ J_a theta_dot. J_p has redundant rows but must have full
    column rank: otherwise the actuators do not fix the passive joints.

    Raises:
        SingularConfigurationError: when J_p loses column rank.
    """
    J_a, J_p = J_c[:, mech.actuated_v], J_c[:, mech.passive_v]
    rank = numerical_rank(J_p)
    if rank < J_p.shape[1]:
        raise SingularConfigurationError(
            f"the actuated joints do not fix the passive ones here: passive closure Jacobian has rank "
            f"{rank} < {J_p.shape[1]} passive joints (an actuation singularity)"
        )
    G = np.zeros((mech.model.nv, len(mech.actuated_v)))
    G[mech.actuated_v] = np.eye(len(mech.actuated_v))
    G[mech.passive_v] = -np.linalg.lstsq(J_p, J_a, rcond=None)[0]
    return G


@dataclasses.dataclass(frozen=True)
class MobilityReport:
    """What the builder reports about a closed mechanism at one assembled configuration.

    Attributes:
        nq, nv: the tree's configuration and velocity sizes.
        rows: closure rows m.
        rank: rank of the closure Jacobian.
        mobility: nv - rank, the mechanism's degrees of freedom.
    """

    nq: int
    nv: int
    rows: int
    rank: int

    @property
    def mobility(self) -> int:
        return self.nv - self.rank

    def __str__(self) -> str:
        return (
            f"nq = {self.nq}, nv = {self.nv}; {self.rows} closure rows of rank {self.rank} "
            f"({self.rows - self.rank} redundant), so mobility {self.mobility}"
        )


def mobility_report(mech: Mechanism, q: np.ndarray) -> MobilityReport:
    """nq, nv, closure rows, their rank and the mobility at an assembled configuration q."""
    J = closure_jacobian(mech, mech.create_data(), q)
    return MobilityReport(mech.model.nq, mech.model.nv, J.shape[0], numerical_rank(J))


@dataclasses.dataclass(frozen=True)
class Projection:
    """Result of a Newton projection onto the closures.

    Attributes:
        q: the configuration on the closures, shape (nq,).
        residual: the final closure residual norm [m, rad].
        iterations: Newton iterations used.
    """

    q: np.ndarray
    residual: float
    iterations: int


def project_configuration(
    mech: Mechanism,
    q: np.ndarray,
    *,
    fixed_v: np.ndarray | None = None,
    tol: float = 1e-13,
    max_iter: int = 50,
    data: pin.Data | None = None,
) -> Projection:
    """Newton on the closure residual: the nearest-in-steps q with r(q) = 0.

    Args:
        mech: the mechanism.
        q: the starting configuration, shape (nq,).
        fixed_v: velocity indices held fixed, e.g. the actuated joints for
            forward kinematics; None moves every joint.
        tol: residual norm to reach [m, rad].
        max_iter: Newton iteration cap.
        data: a Pinocchio Data to work in (default: a fresh one).

    Raises:
        ClosureError: when the residual stays above ``tol``.
    """
    data = mech.create_data() if data is None else data
    free = np.setdiff1d(np.arange(mech.model.nv), [] if fixed_v is None else fixed_v)
    q = np.array(q, dtype=float)
    for iteration in range(max_iter + 1):
        r = closure_residual(mech, data, q)
        norm = float(np.linalg.norm(r))
        if norm <= tol:
            return Projection(q, norm, iteration)
        if iteration == max_iter or not np.isfinite(norm):
            break
        J = closure_jacobian(mech, data, q)[:, free]
        dv = np.zeros(mech.model.nv)
        dv[free] = -np.linalg.lstsq(J, r, rcond=None)[0]
        q = pin.integrate(mech.model, q, dv)
    raise ClosureError(
        f"closure residual {norm:.3g} stayed above the tolerance {tol:.3g} after {max_iter} Newton steps "
        "(the start is too far from an assembly, or the configuration is singular)",
        residual=norm,
        tolerance=tol,
    )


def consistent_acceleration(
    mech: Mechanism, data: pin.Data, q: np.ndarray, v: np.ndarray, theta_ddot: np.ndarray
) -> np.ndarray:
    """The tree acceleration a with S a = theta_ddot and J_c a + Jdot_c v = 0, shape (nv,).

    a = G theta_ddot + a_0, where a_0 has no actuated part and cancels the
    drift: J_p a_0p = -Jdot_c v, solved in least squares (exact on the closures).
    """
    J = closure_jacobian(mech, data, q)
    G = velocity_basis(mech, J)
    drift = closure_drift(mech, data, q, v)
    a = G @ np.asarray(theta_ddot, dtype=float)
    a[mech.passive_v] -= np.linalg.lstsq(J[:, mech.passive_v], drift, rcond=None)[0]
    return a
