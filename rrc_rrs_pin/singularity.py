"""Singularity indicators of the 2-RRC/1-RRS, vectorised over poses.

The velocity map (see kinematics.py) is Jq theta_dot = Jx x_dot with
Jq = diag(l_i1 sin(alpha_i - theta_i)) and Jx rows n_alpha_i^T dP_i/dx. Two
kinds of singularity follow:

- **inverse** (a leg stretched or folded): sin(alpha_i - theta_i) = 0, where
  leg i's reach r_i = |B_i P_i| equals l_i1 + l_i2 or |l_i1 - l_i2|. Beyond
  those limits the pose is unreachable.
- **direct** (the actuators do not hold the platform): det Jx = 0, with

      det Jx = -b4 cos(alpha1) [sin(alpha2) sin(alpha3 - gamma) + sin(alpha3) sin(alpha2 - gamma)].

The conditioning index is the inverse condition number of the
pose-to-actuator Jacobian J = Jq^-1 Jx, made dimensionally homogeneous by
measuring gamma as an arc of radius b4 (the platform's half-width), so that
every column of J is in rad/m. It lies in [0, 1] and is 0 at either kind.

Unlike :func:`rrc_rrs_pin.kinematics.solve_legs`, nothing here raises for an
unreachable or singular pose: maps and motion checks need the values there.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .errors import ParameterError
from .parameters import Parameters
from .working_modes import PAPER_MODE, WorkingMode


@dataclasses.dataclass(frozen=True)
class SingularityIndicators:
    """Singularity indicators at N poses (a single pose gives N = 1).

    Attributes:
        reachable: every leg reaches its target, shape (N,).
        reach_margin: signed distance of each leg's reach r_i inside its
            annulus, min(l_i1 + l_i2 - r_i, r_i - |l_i1 - l_i2|), shape (N, 3)
            [m]; negative where the leg cannot reach.
        stretched: where reach_margin is set by the outer limit (the leg is
            near stretched, or beyond it) rather than the inner one (folded),
            shape (N, 3).
        knee_sine: sin(alpha_i - theta_i), signed, shape (N, 3) [-]; zero at
            an inverse singularity, NaN where the leg cannot reach.
        direct_det: det Jx / b4, signed, shape (N,) [-]; zero at a direct
            singularity, NaN where the pose is unreachable.
        conditioning: 1 / cond(J) of the homogeneous pose-to-actuator
            Jacobian, shape (N,), in [0, 1]; NaN where unreachable.
    """

    reachable: np.ndarray
    reach_margin: np.ndarray
    stretched: np.ndarray
    knee_sine: np.ndarray
    direct_det: np.ndarray
    conditioning: np.ndarray


def indicators(params: Parameters, pose, mode: WorkingMode = PAPER_MODE) -> SingularityIndicators:
    """Reach margins, knee sines, det Jx and the conditioning index at each pose.

    Args:
        params: the mechanism's parameters.
        pose: (x_p, z_p, gamma), shape (3,) or (N, 3) [m, m, rad]; finite.
        mode: the working mode, which picks each leg's inverse-kinematics root.

    Returns:
        The indicators, with a leading axis of N (1 for a single pose).

    Raises:
        ParameterError: when ``pose`` is not of shape (3,) or (N, 3), or not finite.
    """
    pose = np.asarray(pose, dtype=float)
    if pose.shape[-1:] != (3,) or pose.ndim > 2:
        raise ParameterError(f"expected a pose-like array of shape (3,) or (N, 3), got shape {pose.shape}")
    if not np.all(np.isfinite(pose)):
        raise ParameterError("pose-like input contains NaN or infinity")
    pose = np.atleast_2d(pose)
    x, z, g = pose[:, 0], pose[:, 1], pose[:, 2]
    p = params
    l1 = np.array([p.l11, p.l21, p.l31])
    l2 = np.array([p.l12, p.l22, p.l32])
    c, s = np.cos(g), np.sin(g)
    # Each leg's target in its plane (Eq. 10-12), as in kinematics.leg_targets.
    u = np.stack([x + p.b3 - p.b1, p.b4 * c - p.b2, p.b2 - p.b4 * c], axis=1)
    w = np.stack([z, z + p.b4 * s, z - p.b4 * s], axis=1)
    r = np.hypot(u, w)
    outer_gap, inner_gap = (l1 + l2) - r, r - np.abs(l1 - l2)
    reach_margin = np.minimum(outer_gap, inner_gap)
    stretched = outer_gap <= inner_gap
    leg_ok = reach_margin >= 0
    reachable = np.all(leg_ok, axis=1)

    with np.errstate(divide="ignore", invalid="ignore"):
        cos_kappa = np.clip((l1**2 + r**2 - l2**2) / (2 * l1 * r), -1.0, 1.0)
    kappa = np.arccos(np.where(r > 0, cos_kappa, 1.0))
    sign = np.array([knee.kappa_sign for knee in mode])
    theta = np.arctan2(w, u) + sign * kappa
    alpha = np.arctan2(w - l1 * np.sin(theta), u - l1 * np.cos(theta))
    knee_sine = np.where(leg_ok, np.sin(alpha - theta), np.nan)

    a1, a2, a3 = alpha[:, 0], alpha[:, 1], alpha[:, 2]
    Jx = np.zeros((len(pose), 3, 3))
    Jx[:, 0, 0], Jx[:, 0, 1] = np.cos(a1), np.sin(a1)
    # The gamma column is divided by b4: gamma measured as an arc of radius b4.
    Jx[:, 1, 1], Jx[:, 1, 2] = np.sin(a2), np.sin(a2 - g)
    Jx[:, 2, 1], Jx[:, 2, 2] = np.sin(a3), -np.sin(a3 - g)
    direct_det = np.where(reachable, np.linalg.det(Jx), np.nan)

    conditioning = np.full(len(pose), np.nan)
    if np.any(reachable):
        with np.errstate(divide="ignore", invalid="ignore"):
            J = Jx[reachable] / (l1 * knee_sine[reachable])[:, :, None]
        finite = np.all(np.isfinite(J), axis=(1, 2))
        sv = np.linalg.svd(np.where(finite[:, None, None], J, 0.0), compute_uv=False)
        index = np.where(finite & (sv[:, 0] > 0), sv[:, -1] / np.where(sv[:, 0] > 0, sv[:, 0], 1.0), 0.0)
        conditioning[reachable] = index
    return SingularityIndicators(reachable, reach_margin, stretched, knee_sine, direct_det, conditioning)


__all__ = ["SingularityIndicators", "indicators"]
