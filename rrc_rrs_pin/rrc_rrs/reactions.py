"""Closure reactions of the 2-RRC/1-RRS in batch: closed-form closure Jacobian and one 7x7 solve per sample.

The reactions lam solve J_c^T lam = rnea - S^T tau (see dynamics.py for the
convention). J_c has 9 rows of rank 7: the weld's moment rows about Y and Z
are identically zero, since every joint of leg 3 and of the platform's chain
turns about X. Those two components are statically indeterminate, and the
minimum-norm lam sets them to 0. The other 7 rows are independent, and the
equations of the 7 passive joints alone determine them:

    J_p^T lam_r = (rnea - S^T tau)_passive = rnea_passive,

a square 7x7 system per sample, solved for all samples in one batched
``np.linalg.solve``. The actuated rows then hold by construction of tau
(tau = G^T rnea). This equals the minimum-norm least-squares solution of
J_c^T lam = rnea - S^T tau.

J_c itself comes in closed form from the legs' angles: every joint axis is
fixed in the world (-Y for leg 1, X for legs 2 and 3), so a revolute's column
is a x (p_frame - p_joint) over a, and a slider's is a over 0.
"""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError, SingularConfigurationError
from .kinematics import TreeMotion
from .model import Mechanism

_X = np.array([1.0, 0.0, 0.0])


def _cross_x(d_y, d_z):
    """X x (0, d_y, d_z) = (0, -d_z, d_y), the linear column of a revolute about X."""
    return np.stack([np.zeros_like(d_y), -d_z, d_y], axis=-1)


def _cross_minus_y(d_x, d_z):
    """(-Y) x (d_x, 0, d_z) = (-d_z, 0, d_x), the linear column of a revolute about -Y."""
    return np.stack([-d_z, np.zeros_like(d_x), d_x], axis=-1)


def closed_form_closure_jacobian(mech: Mechanism, motion: TreeMotion) -> np.ndarray:
    """J_c of N samples in closed form, shape (N, m, nv), rows and columns as ``closedloop.closure_jacobian``.

    Rows: the spherical joint P1 (3, linear), then the weld at P3 (3 linear,
    3 angular), in world axes; columns by joint name.
    """
    p = mech.params
    th, al = motion.legs.theta, motion.legs.alpha
    ct, st, ca, sa = np.cos(th), np.sin(th), np.cos(al), np.sin(al)
    n = len(th)
    # Knees C_i and distal ends D_i in each leg's plane (u, w); u is X for leg 1, Y for legs 2, 3.
    base_u = np.array([p.b1, p.b2, -p.b2])
    l1 = np.array([p.l11, p.l21, p.l31])
    l2 = np.array([p.l12, p.l22, p.l32])
    c_u, c_w = base_u + l1 * ct, l1 * st
    d_u, d_w = c_u + l2 * ca, c_w + l2 * sa
    z_p = d_w[:, 0]  # leg 1's tip is P1, at the platform's height
    # The closure points: P1 = (x_p + b3, 0, z_p), and S3 = leg 3's distal end (its sleeve's origin).
    s3_y, s3_z = d_u[:, 2], d_w[:, 2]
    J = np.zeros((n, mech.constraint_rows, mech.model.nv))
    col = mech.joint_index_v
    # Spherical joint P1, rows 0-2: J(leg1_tip) - J(platform_P1).
    J[:, 0:3, col("leg1_hip")] = _cross_minus_y(d_u[:, 0] - p.b1, z_p)
    J[:, 0:3, col("leg1_knee")] = _cross_minus_y(d_u[:, 0] - c_u[:, 0], z_p - c_w[:, 0])
    p1_y, p1_z = np.zeros(n), z_p
    for name, (y, z) in (("leg2_hip", (p.b2, 0.0)), ("leg2_knee", (c_u[:, 1], c_w[:, 1])), ("leg2_roll", (d_u[:, 1], d_w[:, 1]))):
        J[:, 0:3, col(name)] = -_cross_x(p1_y - y, p1_z - z)
    J[:, 0:3, col("leg2_slide")] = -_X
    # Weld at P3, rows 3-8: J(leg3_sleeve) - J(platform_P3), both at S3.
    for sign, leg, chain in ((1.0, 2, "leg3"), (-1.0, 1, "leg2")):
        for name, (y, z) in (
            ("hip", (base_u[leg], 0.0)), ("knee", (c_u[:, leg], c_w[:, leg])), ("roll", (d_u[:, leg], d_w[:, leg]))
        ):
            J[:, 3:6, col(f"{chain}_{name}")] = sign * _cross_x(s3_y - y, s3_z - z)
            J[:, 6, col(f"{chain}_{name}")] = sign
        J[:, 3:6, col(f"{chain}_slide")] = sign * _X
    return J


def _kept_rows(mech: Mechanism) -> np.ndarray:
    """The closure rows that are not identically zero: all but the weld's moment rows about Y and Z.

    Every joint of leg 3 and of the platform's chain turns or slides along X
    (module docstring), so the weld's angular rows about Y and Z are zero at
    every configuration; tests/test_reactions.py checks this on Pinocchio's J_c.

    Raises:
        ParameterError: when the remaining rows do not number the passive joints
            (the batched square solve would not apply).
    """
    rows, start = [], 0
    for closure in mech.closures:
        kept = range(closure.rows) if closure.rows == 3 else (0, 1, 2, 3)  # a weld: force, then the moment about X
        rows += [start + r for r in kept]
        start += closure.rows
    if len(rows) != len(mech.passive_v):
        raise ParameterError(
            f"{len(rows)} closure rows are not identically zero, but the mechanism has {len(mech.passive_v)} "
            "passive joints: the reactions need the generic least-squares route"
        )
    return np.array(rows)


def closure_reactions(mech: Mechanism, motion: TreeMotion, generalized: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Minimum-norm closure reactions of N samples, shape (N, m) [N, N m].

    Args:
        mech: the 2-RRC/1-RRS mechanism.
        motion: the samples' tree motion (its legs' angles give J_c).
        generalized: rnea(q, v, a) of the samples, shape (N, nv).
        tau: the driving torques G^T rnea, shape (N, na) (they enter only
            through the actuated rows, which the passive solve does not use;
            kept for the interface and checked for shape).

    Returns:
        lam with J_c^T lam = generalized - S^T tau; the identically zero
        rows' components are 0, which makes it the minimum-norm solution.

    Raises:
        ParameterError: on mismatched shapes.
        SingularConfigurationError: at an actuation singularity (J_p singular).
    """
    generalized, tau = np.asarray(generalized, dtype=float), np.asarray(tau, dtype=float)
    n = len(motion.legs.theta)
    if generalized.shape != (n, mech.model.nv) or tau.shape != (n, len(mech.actuated)):
        raise ParameterError(
            f"generalized must be ({n}, {mech.model.nv}) and tau ({n}, {len(mech.actuated)}), "
            f"got {generalized.shape} and {tau.shape}"
        )
    kept = _kept_rows(mech)
    J = closed_form_closure_jacobian(mech, motion)
    # J_p^T, (N, 7, 7), gathered in one contiguous step: element [n, i, j] = J[n, kept[j], passive[i]].
    Jp_T = J[:, kept[None, :], mech.passive_v[:, None]]
    lam = np.zeros((n, mech.constraint_rows))
    try:
        lam[:, kept] = np.linalg.solve(Jp_T, generalized[:, mech.passive_v, None])[..., 0]
    except np.linalg.LinAlgError:
        raise SingularConfigurationError(
            "the passive closure Jacobian is singular at a sample (an actuation singularity): "
            "the reactions are not determined there"
        ) from None
    return lam


__all__ = ["closed_form_closure_jacobian", "closure_reactions"]
