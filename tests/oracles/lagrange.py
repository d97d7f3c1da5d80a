"""The paper's own Lagrangian dynamics (Eq. 10-28), kept as an independent reference.

This module is written from the paper (Liu, Zhang, Meng 2025), not from
Pinocchio, so that it can check the Pinocchio route built in ``dynamics``. It
imports neither Pinocchio nor ``rrc_rrs_pin.rrc_rrs.kinematics``: it does its own leg
inverse kinematics (Eq. 10-15, with the errata of SPEC.md) and its own
implicit differentiation.

Coordinates. The generalized coordinates are the actuated angles
theta = (theta_1, theta_2, theta_3) [rad]. The dependent coordinates are
q = (alpha_1, alpha_2, alpha_3, x_p, z_p, gamma) [rad, rad, rad, m, m, rad].
A pose is (x_p [m], z_p [m], gamma [rad]).

Leg planes. Each leg is a planar 2R chain from its base joint B_i to its
platform point P_i. In the leg's plane, u is the horizontal axis (+X for leg
1, +Y for legs 2 and 3) and w = Z. The targets of Eq. 10-12 are

    leg 1: u = x_p + b3 - b1,          w = z_p
    leg 2: u = b4 cos(gamma) - b2,     w = z_p + b4 sin(gamma)
    leg 3: u = b2 - b4 cos(gamma),     w = z_p - b4 sin(gamma)

and the chain reaches u = l_i1 cos(theta_i) + l_i2 cos(alpha_i),
w = l_i1 sin(theta_i) + l_i2 sin(alpha_i).

Closure. Eq. 10-12 written as Phi(theta, q) = 0 (6 equations) define q(theta)
locally. Its derivatives (Eq. 25's A_i ... F_i, and their own derivatives,
needed for the velocity terms of Eq. 26-28) follow from implicit
differentiation:

    Phi_q q_theta = -Phi_theta,
    Phi_q q_theta_jk = -sum_a Phi_aa x_a,j x_a,k,

where x = (theta, q). Each equation of Eq. 10-12 is a sum of terms in a single
coordinate, so its Hessian in x is diagonal (Phi_aa above).

Mass model (Eq. 16-24). Every link is a bar with its centroid at mid-length
and inertia J_ij about that centroid, about an axis parallel to its joint
axis (the paper's "about its own centroid"; J11 = 1.3e-3 kg m^2 is close to
the bar's m l^2 / 12 = 1.2e-3, not to its m l^2 / 3 about the joint). The
platform is m0 at P with J_x about X; J_y and J_z never enter.

Dynamics. The generalized inertia J-hat is evaluated from the printed Eq. 25.
It was checked term by term against the kinetic energy of Eq. 23 summed over
all bodies (see ``tests/test_lagrange.py``), and it agrees: the printed
Eq. 25 is complete, with the platform's velocity taken through leg 1 (Eq. 22),
which is why D_i and E_i never appear in it. Its velocity terms are those of
Eq. 26-28, written in Christoffel form; each printed coefficient of Eq. 26-28
equals the corresponding sum of Christoffel symbols. The gravity terms are
those of Eq. 26-28, the gradient of V of Eq. 24.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from rrc_rrs_pin.errors import ParameterError, SingularConfigurationError, UnreachablePoseError
from rrc_rrs_pin.rrc_rrs.parameters import Parameters
from rrc_rrs_pin.rrc_rrs.working_modes import PAPER_MODE, WorkingMode

__all__ = [
    "SINGULAR_TOL",
    "leg_angles",
    "partial_derivatives",
    "second_partial_derivatives",
    "lagrangian_inertia",
    "lagrangian_inertia_derivatives",
    "gravity_torques",
    "velocity_torques",
    "lagrangian_torques",
    "kinetic_energy",
    "potential_energy",
    "theta_rates",
    "theta_accelerations",
]

SINGULAR_TOL = 1e-6
"""Dimensionless singularity threshold.

Leg (inverse) singularity: |sin(alpha_i - theta_i)| below it means the leg is
stretched or folded; the actuator rates scale as 1 / sin(alpha_i - theta_i),
so past 1e6 amplification they carry no useful digits.
Platform (forward) singularity: the measures of :func:`_forward_singularity`
below it mean that theta no longer fixes the platform; A_i ... F_i scale as
their inverse.
"""

_REACH_ROUNDOFF = 1e-12
"""Relative band [-] around the reach limits that is round-off, not a real
excess: a target within it is reported as a singular (stretched or folded)
leg rather than an unreachable one."""

_KEYS = ("A", "B", "C", "D", "E", "F")
"""The paper's names of d q / d theta, in the order of q (Eq. 25)."""


# --------------------------------------------------------------------------
# Input handling
# --------------------------------------------------------------------------


def _as_samples(values, name: str, count: int | None = None) -> tuple[np.ndarray, bool]:
    """Return values as an (N, 3) float array and whether the input was a single (3,) row.

    Raises:
        ParameterError: on a wrong shape, a sample count that differs from
            ``count``, or a non-finite entry.
    """
    array = np.asarray(values, dtype=float)
    single = array.shape == (3,)
    if single:
        array = array[None, :]
    elif array.ndim != 2 or array.shape[1] != 3:
        raise ParameterError(f"{name} must have shape (3,) or (N, 3), got {array.shape}")
    if count is not None and array.shape[0] != count:
        raise ParameterError(
            f"{name} has {array.shape[0]} samples but the pose has {count}; give one row per pose"
        )
    if not np.all(np.isfinite(array)):
        row = int(np.argwhere(~np.isfinite(array))[0, 0])
        raise ParameterError(f"{name} must be finite, got {tuple(array[row])} (sample {row})")
    return array, single


def _pose_text(pose: np.ndarray) -> str:
    return "({:.4g}, {:.4g}, {:.4g})".format(*(float(v) for v in pose))


def _where(index: int, count: int) -> str:
    """Locate a sample in a batch, so that a trajectory's bad sample can be found."""
    return "" if count == 1 else f" (sample {index} of {count})"


def _out(array: np.ndarray, single: bool) -> np.ndarray:
    return array[0] if single else array


def _lengths(p: Parameters) -> tuple[np.ndarray, np.ndarray]:
    """Return (l_i1, l_i2) for i = 1..3, each (3,) [m]."""
    return (
        np.array([p.link_length(i, 1) for i in (1, 2, 3)]),
        np.array([p.link_length(i, 2) for i in (1, 2, 3)]),
    )


# --------------------------------------------------------------------------
# Inverse kinematics (Eq. 10-15)
# --------------------------------------------------------------------------


def _leg_targets(p: Parameters, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return the leg-plane targets (u, w) of Eq. 10-12, each (N, 3) [m]."""
    x, z, gamma = poses.T
    c, s = p.b4 * np.cos(gamma), p.b4 * np.sin(gamma)
    u = np.stack([x + p.b3 - p.b1, c - p.b2, p.b2 - c], axis=1)
    w = np.stack([z, z + s, z - s], axis=1)
    return u, w


def _solve_legs(p: Parameters, poses: np.ndarray, mode: WorkingMode) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form inverse kinematics of the three legs, (theta, alpha), each (N, 3) [rad].

    Raises:
        UnreachablePoseError: a target lies beyond a leg's reach.
        SingularConfigurationError: a leg is (nearly) stretched or folded.
    """
    l1, l2 = _lengths(p)
    u, w = _leg_targets(p, poses)
    r = np.hypot(u, w)
    count = poses.shape[0]

    longest, shortest = l1 + l2, np.abs(l1 - l2)
    band = _REACH_ROUNDOFF * longest
    too_far, too_near = r - longest, shortest - r
    bad = (too_far > band) | (too_near > band)
    if np.any(bad):
        n, i = (int(k) for k in np.argwhere(bad)[0])
        leg = i + 1
        if too_far[n, i] > band[i]:
            excess = float(too_far[n, i])
            limit = f"the leg reaches at most {longest[i]:.4g} m (l{leg}1 + l{leg}2)"
        else:
            excess = float(too_near[n, i])
            limit = f"the leg reaches no closer than {shortest[i]:.4g} m (|l{leg}1 - l{leg}2|)"
        raise UnreachablePoseError(
            f"leg {leg} cannot reach (x_p, z_p, gamma) = {_pose_text(poses[n])}{_where(n, count)}: "
            f"needs {r[n, i]:.4g} m, {limit}, {excess:.3g} m out of reach; "
            "move the pose back inside the workspace",
            leg=leg,
            pose=poses[n],
            excess=excess,
            index=n,
        )

    # Heron's form of the triangle B_i C_i P_i: 4 * area. It keeps the knee
    # angle accurate near the stretched and folded limits, where an arccos of
    # the law of cosines loses half its digits.
    four_area = np.sqrt(
        np.clip((longest + r) * (r - shortest) * (r + shortest) * (longest - r), 0.0, None)
    )
    # sin of the interior angle at the knee C_i; |sin(alpha_i - theta_i)| equals it.
    knee_sine = four_area / (2.0 * l1 * l2)
    folded = knee_sine < SINGULAR_TOL
    if np.any(folded):
        n, i = (int(k) for k in np.argwhere(folded)[0])
        leg = i + 1
        shape = "stretched" if r[n, i] > 0.5 * (longest[i] + shortest[i]) else "folded"
        raise SingularConfigurationError(
            f"leg {leg} is {shape} at (x_p, z_p, gamma) = {_pose_text(poses[n])}{_where(n, count)}: "
            f"|sin(alpha_{leg} - theta_{leg})| = {knee_sine[n, i]:.3g} < {SINGULAR_TOL:g}, so its "
            f"actuator rate is unbounded (target at {r[n, i]:.6g} m from B_{leg}, reach "
            f"{shortest[i]:.4g} m to {longest[i]:.4g} m); move the pose away from the workspace boundary"
        )

    # The angle kappa_i at B_i between the reach line and link B_iC_i
    # (law of cosines, again through the area for accuracy).
    kappa = np.arctan2(four_area, l1**2 + r**2 - l2**2)
    phi = np.arctan2(w, u)
    sign = np.array([knee.kappa_sign for knee in mode])
    theta = phi + sign * kappa
    theta = np.arctan2(np.sin(theta), np.cos(theta))  # wrap to (-pi, pi]
    # Erratum: Eq. 13-15 print "arctan"; only the quadrant-correct atan2 puts
    # alpha_i in (pi/2, pi) along the paper's example.
    alpha = np.arctan2(w - l1 * np.sin(theta), u - l1 * np.cos(theta))
    return theta, alpha


def leg_angles(params: Parameters, pose, mode: WorkingMode = PAPER_MODE) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form inverse kinematics of the three legs (Eq. 13-15, corrected).

    For each leg, phi_i = atan2(w_i, u_i) is the direction from B_i to its
    target and kappa_i the law-of-cosines angle at B_i; then
    theta_i = phi_i + kappa_sign * kappa_i (``Knee.RIGHT``, the paper's mode,
    gives phi_i - kappa_i) and alpha_i = atan2 of the second link's vector.
    This departs from the printed Eq. 13 (its sign error gives -theta_1) and
    from the printed "arctan" for alpha_i (quadrant-correct atan2 here).

    Args:
        params: the mechanism.
        pose: (x_p [m], z_p [m], gamma [rad]), shape (3,) or (N, 3).
        mode: the knee root of each leg.

    Returns:
        (theta, alpha): the base angles theta_i and the absolute angles
        alpha_i of links C_iP_i [rad], each of shape (3,) or (N, 3);
        theta is wrapped to (-pi, pi].

    Raises:
        UnreachablePoseError: a leg cannot reach its target; it names the leg,
            the pose and the excess [m].
        SingularConfigurationError: a leg is (nearly) stretched or folded.
        ParameterError: on a malformed or non-finite pose.
    """
    poses, single = _as_samples(pose, "pose")
    theta, alpha = _solve_legs(params, poses, WorkingMode.of(mode))
    return _out(theta, single), _out(alpha, single)


# --------------------------------------------------------------------------
# Implicit differentiation of Eq. 10-12
# --------------------------------------------------------------------------


class _Kinematics(NamedTuple):
    """The state and its theta-derivatives, for N samples.

    Coordinates x = (theta_1..3, alpha_1..3, x_p, z_p, gamma), indices 0..8.
    """

    poses: np.ndarray  # (N, 3)
    theta: np.ndarray  # (N, 3) [rad]
    alpha: np.ndarray  # (N, 3) [rad]
    first: np.ndarray  # (N, 9, 3): d x_a / d theta_j
    second: np.ndarray | None  # (N, 9, 3, 3): d^2 x_a / d theta_j d theta_k


def _forward_singularity(alpha: np.ndarray, gamma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return the two dimensionless measures whose zeros make Phi_q singular, each (N,).

    With theta locked, Phi_q is block triangular: Eq. 11-12 alone fix
    alpha_2, alpha_3, z_p and gamma, and only Eq. 10 involves alpha_1 and x_p.
    Eliminating gives, up to sign,

        det Phi_q = l12 cos(alpha_1) * l22 l32 b4 *
                    [sin(gamma - alpha_2) sin(alpha_3) + sin(gamma - alpha_3) sin(alpha_2)].

    The first factor vanishes when link C1P1 is vertical: x_p can then slide
    with theta locked. The second vanishes when links C2P2 and C3P3 let the
    platform heave and roll with theta_2 and theta_3 locked. Both measures
    are dimensionless and at most 1 and 2.
    """
    leg1 = np.abs(np.cos(alpha[:, 0]))
    legs23 = np.abs(
        np.sin(gamma - alpha[:, 1]) * np.sin(alpha[:, 2]) + np.sin(gamma - alpha[:, 2]) * np.sin(alpha[:, 1])
    )
    return leg1, legs23


def _closure_jacobians(p: Parameters, theta, alpha, gamma) -> tuple[np.ndarray, np.ndarray]:
    """Return Phi_x (N, 6, 9) and the diagonal Hessians Phi_aa (N, 6, 9) of Eq. 10-12.

    Rows 2(i-1) and 2(i-1)+1 are the u and w equations of leg i, written as
    Phi = (l_i1 cos(theta_i) + l_i2 cos(alpha_i), l_i1 sin(theta_i) + l_i2 sin(alpha_i)) - (u_i, w_i).
    """
    count = theta.shape[0]
    l1, l2 = _lengths(p)
    jac = np.zeros((count, 6, 9))
    hess = np.zeros((count, 6, 9))
    for i in range(3):
        cu, sw = 2 * i, 2 * i + 1
        for col, length, angle in ((i, l1[i], theta[:, i]), (3 + i, l2[i], alpha[:, i])):
            c, s = length * np.cos(angle), length * np.sin(angle)
            jac[:, cu, col], jac[:, sw, col] = -s, c
            hess[:, cu, col], hess[:, sw, col] = -c, -s
    jac[:, 0, 6] = -1.0  # u_1 = x_p + b3 - b1
    jac[:, [1, 3, 5], 7] = -1.0  # w_i = z_p + ...
    bc, bs = p.b4 * np.cos(gamma), p.b4 * np.sin(gamma)
    # -(u_2, w_2) = -(b4 cos(gamma) - b2, z_p + b4 sin(gamma)); leg 3 has the opposite b4 terms.
    for sign, cu, sw in ((1.0, 2, 3), (-1.0, 4, 5)):
        jac[:, cu, 8], jac[:, sw, 8] = sign * bs, -sign * bc
        hess[:, cu, 8], hess[:, sw, 8] = sign * bc, sign * bs
    return jac, hess


def _kinematics(p: Parameters, poses: np.ndarray, mode: WorkingMode, order: int) -> _Kinematics:
    """Solve the legs and differentiate q(theta) implicitly, to first or second order.

    Raises:
        SingularConfigurationError: where Phi_q is singular (see
            :func:`_forward_singularity`), or from the inverse kinematics.
    """
    theta, alpha = _solve_legs(p, poses, mode)
    gamma = poses[:, 2]
    count = poses.shape[0]
    for measure, what in zip(
        _forward_singularity(alpha, gamma),
        (
            "link C1P1 is vertical, |cos(alpha_1)|",
            "links C2P2 and C3P3 let the platform heave and roll with theta_2, theta_3 locked, "
            "|sin(gamma - alpha_2) sin(alpha_3) + sin(gamma - alpha_3) sin(alpha_2)|",
        ),
        strict=True,
    ):
        if np.any(measure < SINGULAR_TOL):
            n = int(np.argmax(measure < SINGULAR_TOL))
            raise SingularConfigurationError(
                f"theta does not determine the platform at (x_p, z_p, gamma) = {_pose_text(poses[n])}"
                f"{_where(n, count)}: {what} = {measure[n]:.3g} < {SINGULAR_TOL:g}, so A_i ... F_i of "
                "Eq. 25 are unbounded; move the pose away from this forward singularity"
            )

    jac, hess = _closure_jacobians(p, theta, alpha, gamma)
    phi_theta, phi_q = jac[:, :, :3], jac[:, :, 3:]
    phi_q_inv = np.linalg.inv(phi_q)
    first = np.empty((count, 9, 3))
    first[:, :3, :] = np.eye(3)
    first[:, 3:, :] = -phi_q_inv @ phi_theta
    second = None
    if order >= 2:
        # Differentiating Phi_x x_theta = 0 once more; theta's own second derivatives vanish.
        curvature = np.einsum("nra,naj,nak->nrjk", hess, first, first)
        second = np.zeros((count, 9, 3, 3))
        second[:, 3:] = -np.einsum("nqr,nrjk->nqjk", phi_q_inv, curvature)
    return _Kinematics(poses, theta, alpha, first, second)


def partial_derivatives(params: Parameters, pose, mode: WorkingMode = PAPER_MODE) -> dict[str, np.ndarray]:
    """The paper's A_i ... F_i (Eq. 25): derivatives of q with respect to theta.

    A_i = d alpha_1/d theta_i, B_i = d alpha_2/d theta_i, C_i = d alpha_3/d theta_i
    [-], D_i = d x_p/d theta_i, E_i = d z_p/d theta_i [m/rad], and
    F_i = d gamma/d theta_i [-], from implicit differentiation of Eq. 10-12
    with theta as the independent coordinates.

    Args:
        params: the mechanism.
        pose: (x_p [m], z_p [m], gamma [rad]), shape (3,) or (N, 3).
        mode: the knee root of each leg.

    Returns:
        {"A": ..., ..., "F": ...}, each of shape (3,) or (N, 3), indexed by i - 1.

    Raises:
        SingularConfigurationError: where the map from theta to the platform
            is singular, or a leg is stretched or folded.
        UnreachablePoseError: a leg cannot reach its target.
    """
    poses, single = _as_samples(pose, "pose")
    kin = _kinematics(params, poses, WorkingMode.of(mode), order=1)
    return {key: _out(kin.first[:, 3 + k, :], single) for k, key in enumerate(_KEYS)}


def second_partial_derivatives(params: Parameters, pose, mode: WorkingMode = PAPER_MODE) -> dict[str, np.ndarray]:
    """Second derivatives of q with respect to theta, e.g. A_jk = d^2 alpha_1/d theta_j d theta_k.

    Args:
        params: the mechanism.
        pose: (x_p [m], z_p [m], gamma [rad]), shape (3,) or (N, 3).
        mode: the knee root of each leg.

    Returns:
        {"A": ..., ..., "F": ...} as in :func:`partial_derivatives`, each of
        shape (3, 3) or (N, 3, 3), symmetric in (j, k) [1/rad, or m/rad^2 for
        D and E].

    Raises:
        SingularConfigurationError, UnreachablePoseError: as
            :func:`partial_derivatives`.
    """
    poses, single = _as_samples(pose, "pose")
    kin = _kinematics(params, poses, WorkingMode.of(mode), order=2)
    return {key: _out(kin.second[:, 3 + k], single) for k, key in enumerate(_KEYS)}


# --------------------------------------------------------------------------
# Generalized inertia (Eq. 25)
# --------------------------------------------------------------------------


class _Factors(NamedTuple):
    """The varying factors of Eq. 25, with a trailing axis K.

    For values K = 1; for derivatives K = 3 and the last index is the theta_k
    of d/d theta_k. Leg-indexed factors have a leading axis i - 1.
    """

    one: np.ndarray  # (N, K): 1, whose derivative is 0
    A: np.ndarray  # (3, N, K)
    B: np.ndarray
    C: np.ndarray
    F: np.ndarray
    c: np.ndarray  # (3, N, K): cos(alpha_i - theta_i)


def _eq25_factors(kin: _Kinematics) -> tuple[_Factors, _Factors | None]:
    """Return the factors of Eq. 25 and, when second derivatives are known, their theta-derivatives."""
    def leg_major(a):  # (N, 3, ...) -> (3, N, ...)
        return np.moveaxis(a, 1, 0)

    rel = kin.alpha - kin.theta  # (N, 3)
    value = _Factors(
        one=np.ones((kin.theta.shape[0], 1)),
        A=leg_major(kin.first[:, 3, :])[..., None],
        B=leg_major(kin.first[:, 4, :])[..., None],
        C=leg_major(kin.first[:, 5, :])[..., None],
        F=leg_major(kin.first[:, 8, :])[..., None],
        c=leg_major(np.cos(rel))[..., None],
    )
    if kin.second is None:
        return value, None
    # d cos(alpha_i - theta_i)/d theta_k = -sin(alpha_i - theta_i) (d alpha_i/d theta_k - delta_ik)
    d_rel = kin.first[:, 3:6, :] - np.eye(3)
    derivative = _Factors(
        one=np.zeros((kin.theta.shape[0], 3)),
        A=leg_major(kin.second[:, 3]),
        B=leg_major(kin.second[:, 4]),
        C=leg_major(kin.second[:, 5]),
        F=leg_major(kin.second[:, 8]),
        c=leg_major(-np.sin(rel)[:, :, None] * d_rel),
    )
    return value, derivative


def _eq25(p: Parameters, a: _Factors, b: _Factors) -> np.ndarray:
    """Eq. 25 as printed, written as a bilinear form in its factors: returns (N, 3, 3, K).

    Every term of Eq. 25 is a constant times a product of two varying factors
    (1 counts as one). Writing the left factor from ``a`` and the right from
    ``b`` gives J-hat for a = b = values, and d J-hat/d theta_k by the product
    rule as _eq25(d, v) + _eq25(v, d), from the same printed formulas.
    """
    A, B, C, F, one = a.A, a.B, a.C, a.F, a.one
    A_, B_, C_, F_, c_, one_ = b.A, b.B, b.C, b.F, b.c, b.one
    J11, J12, J21, J22, J31, J32, Jx = p.J11, p.J12, p.J21, p.J22, p.J31, p.J32, p.Jx
    m0, m11, m12, m21, m22, m31, m32 = p.m0, p.m11, p.m12, p.m21, p.m22, p.m31, p.m32
    l11, l12, l21, l22, l31, l32 = p.l11, p.l12, p.l21, p.l22, p.l31, p.l32

    def diagonal_common(i):
        """The terms J-hat_11, J-hat_22 and J-hat_33 share, for theta_i (index i - 1)."""
        return (
            J12 * A[i] * A_[i] + J22 * B[i] * B_[i] + J32 * C[i] * C_[i]
            + 0.25 * (m12 * l12**2 * A[i] * A_[i] + m22 * l22**2 * B[i] * B_[i] + m32 * l32**2 * C[i] * C_[i])
            + m0 * l12**2 * A[i] * A_[i] + Jx * F[i] * F_[i]
        )  # fmt: skip

    def off_diagonal_common(i, j):
        """The terms J-hat_12, J-hat_13 and J-hat_23 share, for theta_i and theta_j."""
        return (
            J12 * A[i] * A_[j] + J22 * B[i] * B_[j] + J32 * C[i] * C_[j] + Jx * F[i] * F_[j]
            + 0.25 * (m12 * l12**2 * A[i] * A_[j] + m22 * l22**2 * B[i] * B_[j] + m32 * l32**2 * C[i] * C_[j])
            + m0 * l12**2 * A[i] * A_[j]
        )  # fmt: skip

    j11 = (
        J11 * one * one_ + m12 * l11**2 * one * one_ + 0.25 * m11 * l11**2 * one * one_
        + diagonal_common(0)
        + m12 * l11 * l12 * A[0] * c_[0] + 2.0 * m0 * l11 * l12 * A[0] * c_[0] + m0 * l11**2 * one * one_
    )  # fmt: skip
    j22 = (
        J21 * one * one_ + m22 * l21**2 * one * one_ + 0.25 * m21 * l21**2 * one * one_
        + diagonal_common(1)
        + m22 * l21 * l22 * B[1] * c_[1]
    )  # fmt: skip
    j33 = (
        J31 * one * one_ + m32 * l31**2 * one * one_ + 0.25 * m31 * l31**2 * one * one_
        + diagonal_common(2)
        + m32 * l31 * l32 * C[2] * c_[2]
    )  # fmt: skip
    j12 = (
        off_diagonal_common(0, 1)
        + 0.5 * m12 * l11 * l12 * A[1] * c_[0] + 0.5 * m22 * l21 * l22 * B[0] * c_[1]
        + m0 * l11 * l12 * A[1] * c_[0]
    )  # fmt: skip
    j13 = (
        off_diagonal_common(0, 2)
        + 0.5 * m12 * l11 * l12 * A[2] * c_[0] + 0.5 * m32 * l31 * l32 * C[0] * c_[2]
        + m0 * l11 * l12 * A[2] * c_[0]
    )  # fmt: skip
    j23 = (
        off_diagonal_common(1, 2)
        + 0.5 * m22 * l21 * l22 * B[2] * c_[1] + 0.5 * m32 * l31 * l32 * C[1] * c_[2]
    )  # fmt: skip
    return np.stack(
        [np.stack([j11, j12, j13], -2), np.stack([j12, j22, j23], -2), np.stack([j13, j23, j33], -2)], -3
    )


def _inertia(p: Parameters, kin: _Kinematics) -> tuple[np.ndarray, np.ndarray | None]:
    """Return J-hat (N, 3, 3) and, with second derivatives, dJ (N, 3, 3, 3).

    dJ[n, i, j, k] = d J-hat_ij / d theta_k.
    """
    value, derivative = _eq25_factors(kin)
    inertia = _eq25(p, value, value)[..., 0]
    if derivative is None:
        return inertia, None
    return inertia, _eq25(p, derivative, value) + _eq25(p, value, derivative)


def lagrangian_inertia(params: Parameters, pose, mode: WorkingMode = PAPER_MODE) -> np.ndarray:
    """The generalized inertia J-hat of Eq. 25 in theta coordinates [kg m^2].

    T = 1/2 theta_dot^T J-hat theta_dot. The entries are the printed
    J-hat_11 ... J-hat_23 of Eq. 25 with A_i ... F_i from
    :func:`partial_derivatives`; J-hat equals G^T M G of the tree.

    Args:
        params: the mechanism.
        pose: (x_p [m], z_p [m], gamma [rad]), shape (3,) or (N, 3).
        mode: the knee root of each leg.

    Returns:
        The symmetric matrix J-hat, shape (3, 3) or (N, 3, 3) [kg m^2].

    Raises:
        SingularConfigurationError, UnreachablePoseError: as
            :func:`partial_derivatives`.
    """
    poses, single = _as_samples(pose, "pose")
    inertia, _ = _inertia(params, _kinematics(params, poses, WorkingMode.of(mode), order=1))
    return _out(inertia, single)


def lagrangian_inertia_derivatives(params: Parameters, pose, mode: WorkingMode = PAPER_MODE) -> np.ndarray:
    """The analytic derivatives of J-hat (Eq. 25) with respect to theta [kg m^2/rad].

    Obtained by the product rule on the printed Eq. 25, with the second
    derivatives of q from :func:`second_partial_derivatives`.

    Args:
        params: the mechanism.
        pose: (x_p [m], z_p [m], gamma [rad]), shape (3,) or (N, 3).
        mode: the knee root of each leg.

    Returns:
        dJ with dJ[..., i, j, k] = d J-hat_ij / d theta_k, shape (3, 3, 3) or (N, 3, 3, 3).

    Raises:
        SingularConfigurationError, UnreachablePoseError: as
            :func:`partial_derivatives`.
    """
    poses, single = _as_samples(pose, "pose")
    _, d_inertia = _inertia(params, _kinematics(params, poses, WorkingMode.of(mode), order=2))
    return _out(d_inertia, single)


# --------------------------------------------------------------------------
# Torques (Eq. 26-28) and energies (Eq. 24-25)
# --------------------------------------------------------------------------


def _christoffel_terms(d_inertia: np.ndarray, theta_dot: np.ndarray) -> np.ndarray:
    """c_i = sum_jk Gamma_ijk theta_dot_j theta_dot_k, Gamma_ijk = 1/2 (J_ij,k + J_ik,j - J_jk,i)."""
    gamma = 0.5 * (d_inertia + np.swapaxes(d_inertia, -1, -2) - np.moveaxis(d_inertia, -1, -3))
    return np.einsum("nijk,nj,nk->ni", gamma, theta_dot, theta_dot)


def _gravity(p: Parameters, kin: _Kinematics) -> np.ndarray:
    """The g-terms of Eq. 26-28, (N, 3) [N m].

    Eq. 26-28 print, for tau_i,
        (m_i1/2 + m_i2 [+ m0 for i = 1]) g l_i1 cos(theta_i)
        + (m12/2 + m0) g l12 A_i cos(alpha_1) + m22/2 g l22 B_i cos(alpha_2) + m32/2 g l32 C_i cos(alpha_3),
    the platform's weight entering through leg 1 (z_p of Eq. 22).
    """
    l1, l2 = _lengths(p)
    base = np.array([p.m11 / 2 + p.m12 + p.m0, p.m21 / 2 + p.m22, p.m31 / 2 + p.m32])
    upper = np.array([p.m12 / 2 + p.m0, p.m22 / 2, p.m32 / 2])
    direct = base * l1 * np.cos(kin.theta)
    through_alpha = np.einsum("nl,nli->ni", upper * l2 * np.cos(kin.alpha), kin.first[:, 3:6, :])
    return p.g * (direct + through_alpha)


def gravity_torques(params: Parameters, pose, mode: WorkingMode = PAPER_MODE) -> np.ndarray:
    """The gravity terms of Eq. 26-28, g = dV/d theta, with V of Eq. 24 [N m].

    Args:
        params: the mechanism (gravity params.g along -Z, zero potential at OXY).
        pose: (x_p [m], z_p [m], gamma [rad]), shape (3,) or (N, 3).
        mode: the knee root of each leg.

    Returns:
        g, shape (3,) or (N, 3) [N m].

    Raises:
        SingularConfigurationError, UnreachablePoseError: as
            :func:`partial_derivatives`.
    """
    poses, single = _as_samples(pose, "pose")
    return _out(_gravity(params, _kinematics(params, poses, WorkingMode.of(mode), order=1)), single)


def velocity_torques(params: Parameters, pose, theta_dot, mode: WorkingMode = PAPER_MODE) -> np.ndarray:
    """The velocity (Coriolis and centrifugal) terms of Eq. 26-28 [N m].

    c_i = sum_jk Gamma_ijk theta_dot_j theta_dot_k with the Christoffel
    symbols Gamma_ijk = 1/2 (dJ_ij/d theta_k + dJ_ik/d theta_j - dJ_jk/d theta_i)
    of J-hat; every printed coefficient of Eq. 26-28 is one of these sums
    (e.g. the theta_dot_2 theta_dot_3 term of Eq. 26 is 2 Gamma_123). The
    derivatives of J-hat are analytic (:func:`lagrangian_inertia_derivatives`).

    Args:
        params: the mechanism.
        pose: (x_p [m], z_p [m], gamma [rad]), shape (3,) or (N, 3).
        theta_dot: actuator rates [rad/s], same shape as pose.
        mode: the knee root of each leg.

    Returns:
        c, shape (3,) or (N, 3) [N m].

    Raises:
        SingularConfigurationError, UnreachablePoseError: as
            :func:`partial_derivatives`.
        ParameterError: on malformed inputs.
    """
    poses, single = _as_samples(pose, "pose")
    rates, _ = _as_samples(theta_dot, "theta_dot", poses.shape[0])
    _, d_inertia = _inertia(params, _kinematics(params, poses, WorkingMode.of(mode), order=2))
    return _out(_christoffel_terms(d_inertia, rates), single)


def lagrangian_torques(params: Parameters, pose, theta_dot, theta_ddot, mode: WorkingMode = PAPER_MODE) -> np.ndarray:
    """The actuator torques of Eq. 26-28: tau = J-hat theta_ddot + c(theta, theta_dot) + g(theta) [N m].

    Args:
        params: the mechanism.
        pose: (x_p [m], z_p [m], gamma [rad]), shape (3,) or (N, 3).
        theta_dot: actuator rates [rad/s], same shape as pose.
        theta_ddot: actuator accelerations [rad/s^2], same shape as pose.
        mode: the knee root of each leg.

    Returns:
        tau, shape (3,) or (N, 3) [N m].

    Raises:
        SingularConfigurationError, UnreachablePoseError: as
            :func:`partial_derivatives`.
        ParameterError: on malformed inputs.
    """
    poses, single = _as_samples(pose, "pose")
    rates, _ = _as_samples(theta_dot, "theta_dot", poses.shape[0])
    accelerations, _ = _as_samples(theta_ddot, "theta_ddot", poses.shape[0])
    kin = _kinematics(params, poses, WorkingMode.of(mode), order=2)
    inertia, d_inertia = _inertia(params, kin)
    tau = (
        np.einsum("nij,nj->ni", inertia, accelerations)
        + _christoffel_terms(d_inertia, rates)
        + _gravity(params, kin)
    )
    return _out(tau, single)


def kinetic_energy(params: Parameters, pose, theta_dot, mode: WorkingMode = PAPER_MODE) -> np.ndarray:
    """The kinetic energy of Eq. 25, T = 1/2 theta_dot^T J-hat theta_dot [J].

    Args:
        params: the mechanism.
        pose: (x_p [m], z_p [m], gamma [rad]), shape (3,) or (N, 3).
        theta_dot: actuator rates [rad/s], same shape as pose.
        mode: the knee root of each leg.

    Returns:
        T, a scalar array () or shape (N,) [J].

    Raises:
        SingularConfigurationError, UnreachablePoseError: as
            :func:`partial_derivatives`.
        ParameterError: on malformed inputs.
    """
    poses, single = _as_samples(pose, "pose")
    rates, _ = _as_samples(theta_dot, "theta_dot", poses.shape[0])
    inertia, _ = _inertia(params, _kinematics(params, poses, WorkingMode.of(mode), order=1))
    return _out(0.5 * np.einsum("ni,nij,nj->n", rates, inertia, rates), single)


def potential_energy(params: Parameters, pose, mode: WorkingMode = PAPER_MODE) -> np.ndarray:
    """The potential energy of Eq. 24, V = sum_ij m_ij g z_ij + m0 g z_p [J].

    The centroid heights z_ij are those of Eq. 16-21 (mid-length of each
    link); zero potential at the OXY plane.

    Args:
        params: the mechanism.
        pose: (x_p [m], z_p [m], gamma [rad]), shape (3,) or (N, 3).
        mode: the knee root of each leg.

    Returns:
        V, a scalar array () or shape (N,) [J].

    Raises:
        SingularConfigurationError, UnreachablePoseError: as :func:`leg_angles`.
        ParameterError: on a malformed pose.
    """
    poses, single = _as_samples(pose, "pose")
    theta, alpha = _solve_legs(params, poses, WorkingMode.of(mode))
    p = params
    l1, l2 = _lengths(p)
    m1 = np.array([p.m11, p.m21, p.m31])
    m2 = np.array([p.m12, p.m22, p.m32])
    z_lower = 0.5 * l1 * np.sin(theta)  # Eq. 16, 18, 20
    z_upper = l1 * np.sin(theta) + 0.5 * l2 * np.sin(alpha)  # Eq. 17, 19, 21
    energy = p.g * ((m1 * z_lower + m2 * z_upper).sum(axis=1) + p.m0 * poses[:, 1])
    return _out(energy, single)


# --------------------------------------------------------------------------
# Rates: from the platform's motion to theta's
# --------------------------------------------------------------------------


def _target_rates(p: Parameters, poses, pose_dot, pose_ddot=None):
    """Time derivatives of the leg-plane targets (u, w) of Eq. 10-12, each (N, 3)."""
    gamma = poses[:, 2]
    x_dot, z_dot, g_dot = pose_dot.T
    bc, bs = p.b4 * np.cos(gamma), p.b4 * np.sin(gamma)
    u_dot = np.stack([x_dot, -bs * g_dot, bs * g_dot], axis=1)
    w_dot = np.stack([z_dot, z_dot + bc * g_dot, z_dot - bc * g_dot], axis=1)
    if pose_ddot is None:
        return u_dot, w_dot
    x_dd, z_dd, g_dd = pose_ddot.T
    du = -(bc * g_dot**2 + bs * g_dd)  # d^2/dt^2 of b4 cos(gamma)
    dw = bc * g_dd - bs * g_dot**2  # d^2/dt^2 of b4 sin(gamma)
    u_dd = np.stack([x_dd, du, -du], axis=1)
    w_dd = np.stack([z_dd, z_dd + dw, z_dd - dw], axis=1)
    return u_dot, w_dot, u_dd, w_dd


def _leg_rates(p, theta, alpha, u_dot, w_dot):
    """Solve l1 theta_dot e(theta) + l2 alpha_dot e(alpha) = (u_dot, w_dot), e(a) = (-sin a, cos a)."""
    l1, l2 = _lengths(p)
    knee = np.sin(alpha - theta)  # nonzero: _solve_legs rejects stretched and folded legs
    theta_dot = (u_dot * np.cos(alpha) + w_dot * np.sin(alpha)) / (l1 * knee)
    alpha_dot = -(u_dot * np.cos(theta) + w_dot * np.sin(theta)) / (l2 * knee)
    return theta_dot, alpha_dot


def theta_rates(params: Parameters, pose, pose_dot, mode: WorkingMode = PAPER_MODE) -> np.ndarray:
    """Actuator rates theta_dot from the platform's rates, by differentiating Eq. 10-12 in time.

    Per leg, l_i1 theta_dot_i e(theta_i) + l_i2 alpha_dot_i e(alpha_i) =
    (u_dot_i, w_dot_i) with e(a) = (-sin a, cos a), solved in closed form.

    Args:
        params: the mechanism.
        pose: (x_p [m], z_p [m], gamma [rad]), shape (3,) or (N, 3).
        pose_dot: (x_p_dot [m/s], z_p_dot [m/s], gamma_dot [rad/s]), same shape.
        mode: the knee root of each leg.

    Returns:
        theta_dot, shape (3,) or (N, 3) [rad/s].

    Raises:
        SingularConfigurationError, UnreachablePoseError: as :func:`leg_angles`.
        ParameterError: on malformed inputs.
    """
    poses, single = _as_samples(pose, "pose")
    rates, _ = _as_samples(pose_dot, "pose_dot", poses.shape[0])
    theta, alpha = _solve_legs(params, poses, WorkingMode.of(mode))
    theta_dot, _ = _leg_rates(params, theta, alpha, *_target_rates(params, poses, rates))
    return _out(theta_dot, single)


def theta_accelerations(
    params: Parameters, pose, pose_dot, pose_ddot, mode: WorkingMode = PAPER_MODE
) -> np.ndarray:
    """Actuator accelerations theta_ddot from the platform's motion, by differentiating Eq. 10-12 twice.

    Per leg, l_i1 theta_ddot_i e(theta_i) + l_i2 alpha_ddot_i e(alpha_i) =
    (u_ddot_i, w_ddot_i) + l_i1 theta_dot_i^2 d(theta_i) + l_i2 alpha_dot_i^2 d(alpha_i),
    with e(a) = (-sin a, cos a) and d(a) = (cos a, sin a).

    Args:
        params: the mechanism.
        pose: (x_p [m], z_p [m], gamma [rad]), shape (3,) or (N, 3).
        pose_dot: platform rates [m/s, m/s, rad/s], same shape.
        pose_ddot: platform accelerations [m/s^2, m/s^2, rad/s^2], same shape.
        mode: the knee root of each leg.

    Returns:
        theta_ddot, shape (3,) or (N, 3) [rad/s^2].

    Raises:
        SingularConfigurationError, UnreachablePoseError: as :func:`leg_angles`.
        ParameterError: on malformed inputs.
    """
    poses, single = _as_samples(pose, "pose")
    rates, _ = _as_samples(pose_dot, "pose_dot", poses.shape[0])
    accelerations, _ = _as_samples(pose_ddot, "pose_ddot", poses.shape[0])
    theta, alpha = _solve_legs(params, poses, WorkingMode.of(mode))
    u_dot, w_dot, u_dd, w_dd = _target_rates(params, poses, rates, accelerations)
    theta_dot, alpha_dot = _leg_rates(params, theta, alpha, u_dot, w_dot)
    l1, l2 = _lengths(params)
    # Move the centripetal terms to the right-hand side; what is left is the rate equation again.
    u_rhs = u_dd + l1 * theta_dot**2 * np.cos(theta) + l2 * alpha_dot**2 * np.cos(alpha)
    w_rhs = w_dd + l1 * theta_dot**2 * np.sin(theta) + l2 * alpha_dot**2 * np.sin(alpha)
    theta_ddot, _ = _leg_rates(params, theta, alpha, u_rhs, w_rhs)
    return _out(theta_ddot, single)
