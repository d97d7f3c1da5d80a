"""Closed-form reduced dynamics of the 2-RRC/1-RRS in platform coordinates x = (x_p, z_p, gamma).

One kernel serves two callers: the single-trajectory loop, which calls it with
Python floats and the ``math`` module (a few microseconds per evaluation,
where numpy's per-call overhead would cost tens), and the batched rollouts,
which call it with arrays of shape (B,) and numpy. The maths is written once.

Kinematics (see kinematics.py). Each leg i is a planar 2R chain reaching its
target (u_i, w_i), written for all three legs as

    u = u0 + ex x_p + eu b4 cos(gamma),     w = z_p + ew b4 sin(gamma)

(leg 1: u0 = b3 - b1, ex = 1, eu = ew = 0; leg 2: u0 = -b2, eu = ew = 1;
leg 3: u0 = b2, eu = ew = -1). With s, c = sin, cos(alpha - theta), the rows
of H = d(theta, alpha)/dx are h_theta = n_alpha . dP/dx / (l1 s) and
h_alpha = -n_theta . dP/dx / (l2 s); the accelerations at x_ddot = 0 follow
from the target's quadratic part (u_ddot0, w_ddot0) as in kinematics.py.

Dynamics. Every body of the tree is a bar turning in its leg's plane, or the
platform, which translates in (x_p, z_p) and turns about X (Jx only). With
A = J1 + m1 l1^2/4 + m2 l1^2, C = J2 + m2 l2^2/4 and D = m2 l1 l2 / 2 a leg's
kinetic energy is T = (A theta_dot^2 + C alpha_dot^2) / 2 + D c theta_dot alpha_dot,
so Lagrange's equations of the leg at (theta_ddot0, alpha_ddot0) are

    Q_theta = A theta_ddot0 + D c alpha_ddot0 - D s alpha_dot^2 + g (m1 l1/2 + m2 l1) cos(theta)
    Q_alpha = C alpha_ddot0 + D c theta_ddot0 + D s theta_dot^2 + g m2 (l2/2) cos(alpha).

Projected on x (virtual work), with the platform's diag(m0, m0, Jx) and its
weight m0 g along z_p:

    Mx = sum_i A h_th h_th^T + C h_al h_al^T + D c (h_th h_al^T + h_al h_th^T) + diag(m0, m0, Jx)
    b  = sum_i h_th Q_theta + h_al Q_alpha + (0, m0 g, 0)
    Mx x_ddot = sum_i h_th,i tau_i - b.

Mx = H^T M H and b = H^T rnea(q, v, a0) of the URDF tree (tests/test_reduced.py
checks both against Pinocchio's crba and rnea to 1e-12).
"""

from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace
from typing import NamedTuple

import numpy as np

from .parameters import Parameters
from .working_modes import WorkingMode

SCALAR = SimpleNamespace(sin=math.sin, cos=math.cos, atan2=math.atan2, sqrt=math.sqrt)
"""The maths of Python floats, for one trajectory at a time."""

VECTOR = SimpleNamespace(sin=np.sin, cos=np.cos, atan2=np.arctan2, sqrt=np.sqrt)
"""The same maths on arrays of shape (B,), for batches."""

LEGS = 3

SLIDING_LEG = 1
"""The leg whose target moves with x_p (leg 1, the R-R-S); the others' move with gamma."""


class LegConstants(NamedTuple):
    """The numbers one leg's kernel needs, each a float or an array (B,) for batched parameters.

    A NamedTuple, so that the kernel unpacks all of them in one step.

    Attributes:
        l1, l2: link lengths [m].
        u0, ex, eu, ew: the target map (module docstring) [m, -, -, -].
        sign: the working mode's kappa sign [-].
        A, C, D: inertia coefficients of the leg's kinetic energy [kg m^2].
        g_theta, g_alpha: gravity moment amplitudes g (m1 l1/2 + m2 l1), g m2 l2/2 [N m].
        l1l1_l2l2: l1^2 - l2^2 [m^2], for the law of cosines.
        inv_l1, inv_l2, half_inv_l1: 1/l1, 1/l2, 1/(2 l1) [1/m], so that the kernel multiplies.
    """

    l1: float
    l2: float
    u0: float
    ex: float
    eu: float
    ew: float
    sign: float
    A: float
    C: float
    D: float
    g_theta: float
    g_alpha: float
    l1l1_l2l2: float
    inv_l1: float
    inv_l2: float
    half_inv_l1: float


@dataclasses.dataclass(frozen=True)
class ReducedConstants:
    """All constants of the kernel: the three legs and the platform.

    Attributes:
        legs: one LegConstants per leg.
        b4: half-distance of the platform's cylinder lines [m].
        m0: platform mass [kg]; Jx its inertia about X [kg m^2].
        weight: m0 g [N].
    """

    legs: tuple[LegConstants, ...]
    b4: float
    m0: float
    Jx: float
    weight: float

    @classmethod
    def from_parameters(cls, params: Parameters, mode: WorkingMode) -> ReducedConstants:
        """Constants of one mechanism in one working mode."""
        p, g = params, params.g
        maps = ((p.b3 - p.b1, 1.0, 0.0, 0.0), (-p.b2, 0.0, 1.0, 1.0), (p.b2, 0.0, -1.0, -1.0))
        legs = []
        for i, ((u0, ex, eu, ew), knee) in enumerate(zip(maps, mode), start=1):
            l1, l2 = p.link_length(i, 1), p.link_length(i, 2)
            m1, m2 = p.link_mass(i, 1), p.link_mass(i, 2)
            J1, J2 = p.link_inertia(i, 1), p.link_inertia(i, 2)
            legs.append(LegConstants(
                l1, l2, u0, ex, eu, ew, knee.kappa_sign,
                A=J1 + m1 * l1**2 / 4 + m2 * l1**2, C=J2 + m2 * l2**2 / 4, D=m2 * l1 * l2 / 2,
                g_theta=g * (m1 * l1 / 2 + m2 * l1), g_alpha=g * m2 * l2 / 2, l1l1_l2l2=l1 * l1 - l2 * l2,
                inv_l1=1.0 / l1, inv_l2=1.0 / l2, half_inv_l1=0.5 / l1,
            ))
        return cls(tuple(legs), p.b4, p.m0, p.Jx, p.m0 * g)

    @classmethod
    def stack(cls, constants: list[ReducedConstants]) -> ReducedConstants:
        """Batch B sets of constants into one whose fields are arrays (B,)."""
        def column(values):
            return np.array(values, dtype=float)

        legs = tuple(
            LegConstants(*(column([c.legs[i][j] for c in constants]) for j in range(len(LegConstants._fields))))
            for i in range(LEGS)
        )
        return cls(legs, *(column([getattr(c, name) for c in constants]) for name in ("b4", "m0", "Jx", "weight")))


SIN_KNEE_TOLERANCE = 1e-6
"""|sin(alpha - theta)| below this is a stretched or folded leg (as kinematics.LEG_SINGULARITY_TOLERANCE) [-]."""


class OutOfReach(Exception):
    """Internal, scalar kernel only: leg ``args[0]`` cannot reach its target, or is stretched or folded.

    ``args[1]`` is sin(kappa)^2 (<= 0 or NaN: out of reach), ``args[2]`` |sin(alpha - theta)| (NaN if not reached).
    """


def evaluate(kc: ReducedConstants, x, xd, ops):
    """Reduced terms at (x, x_dot), scalar or batched.

    theta_i = phi_i + sign kappa_i is formed through its cosine and sine
    (phi from (u, w) / r, kappa by the law of cosines), which saves four
    transcendental calls per leg in the scalar loop; alpha's cosine and sine
    are (P_i - C_i) / l2, exact on the closure.

    Args:
        kc: the constants (floats, or arrays (B,)).
        x, xd: (x_p, z_p, gamma) and its rate, each a 3-sequence of floats or of arrays (B,).
        ops: SCALAR or VECTOR.

    Returns:
        (Mx, b, legs, reach): Mx = (m00, m01, m02, m11, m12, m22) and
        b = (b0, b1, b2) (module docstring); legs holds per leg (theta,
        alpha, h_theta, h_alpha, theta_dot, alpha_dot, theta_ddot0,
        alpha_ddot0, sin_knee) with h_theta, h_alpha 3-tuples; reach is the
        smallest sin(kappa)^2 over the legs, <= 0 or NaN where a leg cannot
        reach (batched only; scalar: None, it raises instead).

    Raises:
        OutOfReach: scalar kernel only, when a leg cannot reach its target
            or is stretched or folded.
    """
    scalar = ops is SCALAR
    sqrt, atan2 = ops.sqrt, ops.atan2
    x_p, z_p, gamma = x
    xpd, zpd, gd = xd
    cg, sg = ops.cos(gamma), ops.sin(gamma)
    b4c, b4s = kc.b4 * cg, kc.b4 * sg
    m00 = m11 = kc.m0
    m22 = kc.Jx
    m01 = m02 = m12 = b0 = b2 = 0.0
    b1 = kc.weight
    gd2 = gd * gd
    legs = []
    reach = None
    for leg, (l1, l2, u0, ex, eu, ew, sign, A, C, D, g_theta, g_alpha, l1l1_l2l2, inv_l1, inv_l2, half_inv_l1) in enumerate(
        kc.legs, start=1
    ):
        slides = leg == SLIDING_LEG
        if slides:
            u, w = u0 + ex * x_p, z_p
        else:
            u, w = u0 + eu * b4c, z_p + ew * b4s
        r2 = u * u + w * w
        r = sqrt(r2)
        inv_r = 1.0 / r
        cos_kappa = (l1l1_l2l2 + r2) * half_inv_l1 * inv_r
        sin2 = 1.0 - cos_kappa * cos_kappa
        if scalar:
            if not sin2 > 0.0:  # also catches NaN
                raise OutOfReach(leg, sin2, float("nan"))
            sin_kappa = sign * sqrt(sin2)
        else:
            reach = sin2 if reach is None else np.minimum(reach, sin2)
            sin_kappa = sign * sqrt(np.maximum(sin2, 0.0))
        ct = (u * cos_kappa - w * sin_kappa) * inv_r  # cos(phi + sign kappa)
        st = (w * cos_kappa + u * sin_kappa) * inv_r
        ca, sa = (u - l1 * ct) * inv_l2, (w - l1 * st) * inv_l2
        s = sa * ct - ca * st  # sin(alpha - theta)
        c = ca * ct + sa * st
        if scalar and abs(s) < SIN_KNEE_TOLERANCE:
            raise OutOfReach(leg, sin2, abs(s))
        inv_s = 1.0 / s
        i1s, i2s = inv_l1 * inv_s, inv_l2 * inv_s
        Dc, Ds = D * c, D * s
        # Leg 1's target moves with x_p only (eu = ew = 0), legs 2 and 3's with
        # gamma only (ex = 0): each branch drops the H entries that vanish.
        if slides:
            # dP/dx columns: du/dx = (ex, 0, 0), dw/dx = (0, 1, 0)
            ht0, ht1, ht2 = ca * ex * i1s, sa * i1s, 0.0
            ha0, ha1, ha2 = -ct * ex * i2s, -st * i2s, 0.0
            td = ht0 * xpd + ht1 * zpd
            ad = ha0 * xpd + ha1 * zpd
            td2, ad2 = td * td, ad * ad
            tdd = (l1 * c * td2 + l2 * ad2) * i1s
            add = -(l1 * td2 + l2 * c * ad2) * i2s
            Qt = A * tdd + Dc * add - Ds * ad2 + g_theta * ct
            Qa = C * add + Dc * tdd + Ds * td2 + g_alpha * ca
            # A h_t h_t^T + C h_a h_a^T + D c (h_t h_a^T + h_a h_t^T) = h_t P^T + h_a R^T
            P0, P1 = A * ht0 + Dc * ha0, A * ht1 + Dc * ha1
            R0, R1 = C * ha0 + Dc * ht0, C * ha1 + Dc * ht1
            m00 = m00 + ht0 * P0 + ha0 * R0
            m01 = m01 + ht0 * P1 + ha0 * R1
            m11 = m11 + ht1 * P1 + ha1 * R1
            b0 = b0 + ht0 * Qt + ha0 * Qa
            b1 = b1 + ht1 * Qt + ha1 * Qa
        else:
            # dP/dx columns: du/dx = (0, 0, -eu b4 sin g), dw/dx = (0, 1, ew b4 cos g)
            du2, dw2 = -eu * b4s, ew * b4c
            ht0, ht1, ht2 = 0.0, sa * i1s, (ca * du2 + sa * dw2) * i1s
            ha0, ha1, ha2 = 0.0, -st * i2s, -(ct * du2 + st * dw2) * i2s
            td = ht1 * zpd + ht2 * gd
            ad = ha1 * zpd + ha2 * gd
            td2, ad2 = td * td, ad * ad
            # The target's acceleration at x_ddot = 0, then the legs' (kinematics.py).
            uq, wq = -eu * b4c * gd2, -ew * b4s * gd2
            tdd = (ca * uq + sa * wq + l1 * c * td2 + l2 * ad2) * i1s
            add = -(ct * uq + st * wq + l1 * td2 + l2 * c * ad2) * i2s
            Qt = A * tdd + Dc * add - Ds * ad2 + g_theta * ct
            Qa = C * add + Dc * tdd + Ds * td2 + g_alpha * ca
            P1, P2 = A * ht1 + Dc * ha1, A * ht2 + Dc * ha2
            R1, R2 = C * ha1 + Dc * ht1, C * ha2 + Dc * ht2
            m11 = m11 + ht1 * P1 + ha1 * R1
            m12 = m12 + ht1 * P2 + ha1 * R2
            m22 = m22 + ht2 * P2 + ha2 * R2
            b1 = b1 + ht1 * Qt + ha1 * Qa
            b2 = b2 + ht2 * Qt + ha2 * Qa
        legs.append((atan2(st, ct), atan2(sa, ca), (ht0, ht1, ht2), (ha0, ha1, ha2), td, ad, tdd, add, s))
    return (m00, m01, m02, m11, m12, m22), (b0, b1, b2), legs, reach


def solve_symmetric(m, r):
    """x with M x = r for a symmetric 3x3 M = (m00, m01, m02, m11, m12, m22), by the adjugate.

    Works on floats and on arrays alike; Mx is positive definite away from
    singularities, so the determinant is > 0.
    """
    m00, m01, m02, m11, m12, m22 = m
    r0, r1, r2 = r
    c00 = m11 * m22 - m12 * m12
    c01 = m02 * m12 - m01 * m22
    c02 = m01 * m12 - m02 * m11
    c11 = m00 * m22 - m02 * m02
    c12 = m01 * m02 - m00 * m12
    c22 = m00 * m11 - m01 * m01
    inv_det = 1.0 / (m00 * c00 + m01 * c01 + m02 * c02)
    return (
        (c00 * r0 + c01 * r1 + c02 * r2) * inv_det,
        (c01 * r0 + c11 * r1 + c12 * r2) * inv_det,
        (c02 * r0 + c12 * r1 + c22 * r2) * inv_det,
    )
