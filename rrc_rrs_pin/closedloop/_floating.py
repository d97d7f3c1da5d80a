"""Floating bases: assembly with the base pose given, and the base's motion prescribed like an actuator's.

A floating base (``root="free_flyer"``, or an MJCF ``<freejoint>``) adds a
free-flyer joint whose 6 motions no closure fixes and no actuator drives.
Forward dynamics and simulation need nothing more: the tree's equations of
motion hold the base's dynamics, ``pin.integrate`` its Lie group. The
routes built on the velocity basis G (J G = 0, S G = I) do: there the
base's motions would pass for internal modes, and inverse dynamics would
return torques with the base in free fall. So those routes refuse a
floating mechanism (see ``_closures.actuation_bases``), and
:func:`base_prescribed` gives the view in which the base's 6 velocities are
prescribed beside the actuators:

    v = G [theta_dot ; v_base],    tau_ext = G^T rnea(q, v, a) = [tau ; w_base],

where v_base is the free-flyer's velocity (linear then angular, base axes)
and w_base the wrench (force then moment at the base origin, base axes
[N, N m]) that the prescribed base motion needs: what contacts or a
fixture would supply.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin

from ._assembly import Assembly, project_configuration
from ._errors import ParameterError
from ._inverse import inverse_dynamics
from ._mechanism import Mechanism

BASE_COMPONENTS = ("vx", "vy", "vz", "wx", "wy", "wz")
"""The free-flyer's velocity components, in base axes: linear [m/s], then angular [rad/s]."""


def _require_floating(mech: Mechanism) -> None:
    if mech.base_joint is None:
        raise ParameterError("this mechanism has a fixed base; load it with root='free_flyer' (or an MJCF <freejoint>) for a floating one")


def base_prescribed(mech: Mechanism) -> Mechanism:
    """A view of a floating mechanism with the base's 6 velocities prescribed after the actuators.

    Its ``actuated_v`` is the actuators' then the base's velocity indices,
    its ``actuated`` names them (``"<base> (vx)"``, ...), so that
    :func:`velocity_basis`, :func:`consistent_velocity`,
    :func:`consistent_acceleration`, :func:`inverse_dynamics` and
    :func:`mobility_report` take [theta ; base] inputs and give
    [tau ; base wrench]. Use it for those routes only; the mechanism itself
    is what forward dynamics and simulation take.

    Raises:
        ParameterError: for a fixed-base mechanism.
    """
    _require_floating(mech)
    actuated_v = np.concatenate([mech.actuated_v, mech.base_v])
    return dataclasses.replace(
        mech,
        actuated=(*mech.actuated, *(f"{mech.base_joint} ({c})" for c in BASE_COMPONENTS)),
        actuated_v=actuated_v,
        passive_v=np.setdiff1d(np.arange(mech.model.nv), actuated_v),
    )


def assemble_floating(mech: Mechanism, theta, base_pose, q_guess=None, *, tol: float | None = None) -> Assembly:
    """The configuration with the base at ``base_pose``, the actuators at theta and every closure satisfied.

    Args:
        mech: a floating mechanism.
        theta: actuator positions, shape (na,) [rad or m].
        base_pose: the base frame's placement in the world, a pin.SE3 or
            (x, y, z, qx, qy, qz, qw).
        q_guess: a configuration near the wanted branch (default neutral).
        tol: the residual to reach (default the assembly's).

    Raises:
        ParameterError: for a fixed base, or inputs of the wrong shape.
        ClosureError: when no assembly is reached.
    """
    _require_floating(mech)
    model = mech.model
    theta = np.asarray(theta, dtype=float)
    if theta.shape != (len(mech.actuated),) or not np.isfinite(theta).all():
        raise ParameterError(f"theta must be {len(mech.actuated)} finite values for {', '.join(mech.actuated)}, got {theta!r}")
    pose = pin.SE3ToXYZQUAT(base_pose) if isinstance(base_pose, pin.SE3) else np.asarray(base_pose, dtype=float)
    if pose.shape != (7,) or not np.isfinite(pose).all() or not np.linalg.norm(pose[3:]) > 0:
        raise ParameterError(f"base_pose must be a pin.SE3 or (x, y, z, qx, qy, qz, qw), got {base_pose!r}")
    q = pin.neutral(model) if q_guess is None else np.array(q_guess, dtype=float)
    if q.shape != (model.nq,):
        raise ParameterError(f"q_guess must have shape ({model.nq},), got {q.shape}")
    base_id = model.getJointId(mech.base_joint)
    base = model.joints[base_id]
    # The free-flyer moves its frame relative to its placement on the world (a URDF floating joint's origin).
    pose = np.r_[pose[:3], pose[3:] / np.linalg.norm(pose[3:])]
    pose = pin.SE3ToXYZQUAT(model.jointPlacements[base_id].inverse() * pin.XYZQUATToSE3(pose))
    q[base.idx_q : base.idx_q + 7] = pose
    q[mech.actuated_q] = theta
    q = pin.normalize(model, q)
    options = {} if tol is None else {"tol": tol}
    return project_configuration(mech, q, fixed_v=np.concatenate([mech.actuated_v, mech.base_v]), max_iter=100, **options)


@dataclasses.dataclass(frozen=True)
class FloatingInverseDynamics:
    """Inverse dynamics of a floating mechanism with the base's motion prescribed.

    Attributes:
        tau: actuator torques, shape (na,) or (N, na) [N m or N].
        base_wrench: what the base's prescribed motion needs from outside,
            force then moment at the base origin in base axes, shape (6,) or
            (N, 6) [N, N m]: the weight, for a base held still.
        reactions: minimum-norm closure reactions (see ``_closures``).
        a: the tree acceleration used (internal modes corrected).
    """

    tau: np.ndarray
    base_wrench: np.ndarray
    reactions: np.ndarray
    a: np.ndarray


def floating_inverse_dynamics(mech: Mechanism, q, v, a) -> FloatingInverseDynamics:
    """Actuator torques and the base wrench for a consistent motion (q, v, a), base motion included in v and a.

    Build v and a in :func:`base_prescribed`'s view (``consistent_velocity``
    with [theta_dot ; v_base] and ``consistent_acceleration`` likewise).

    Raises:
        ParameterError: for a fixed base, or a state off the closures.
    """
    result = inverse_dynamics(base_prescribed(mech), q, v, a)
    na = len(mech.actuated)
    return FloatingInverseDynamics(result.tau[..., :na], result.tau[..., na:], result.reactions, result.a)
