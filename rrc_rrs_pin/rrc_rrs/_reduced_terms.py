"""Closed-form reduced dynamics of the 2-RRC/1-RRS in platform coordinates x = (x_p, z_p, gamma).

The maths is written once, as one kernel that runs three ways (see "The
kernel" below): on Python floats with ``math`` for the single-trajectory loop
(a few microseconds per evaluation, where numpy's per-call overhead would cost
tens), on arrays of shape (B,) with numpy for the batched rollouts, and
compiled by numba, when it is installed, for the single loop again.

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
import os
import types
from typing import NamedTuple

import numpy as np

from .kinematics import LEG_SINGULARITY_TOLERANCE  # the one tolerance of a stretched or folded leg
from .parameters import Parameters
from .working_modes import WorkingMode

SCALAR = "scalar"
"""``evaluate`` on Python floats, for one state at a time."""

VECTOR = "vector"
"""``evaluate`` on arrays of shape (B,), for batches."""

LEGS = 3

SLIDING_LEG = 1
"""The leg whose target moves with x_p (leg 1, the R-R-S); the others' move with gamma."""


class LegConstants(NamedTuple):
    """The numbers one leg's kernel needs, each a float or an array (B,) for batched parameters.

    A NamedTuple: the kernel indexes it as it indexes a row of the (3, 16)
    array that the compiled kernel takes.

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

    def legs_tuple(self) -> tuple[LegConstants, ...]:
        """The legs' constants as the pure-Python kernel takes them."""
        return self.legs

    def legs_array(self) -> np.ndarray:
        """The legs' constants as one (3, 16) array, as the compiled kernel takes them."""
        return np.array(self.legs, dtype=float)




class OutOfReach(Exception):
    """Internal, scalar kernel only: leg ``args[0]`` cannot reach its target, or is stretched or folded.

    ``args[1]`` is sin(kappa)^2 (<= 0 or NaN: out of reach), ``args[2]`` |sin(alpha - theta)| (NaN if not reached).
    """


# --- The kernel ----------------------------------------------------------------
# Written once, in plain arithmetic on names it takes from its globals (sqrt,
# sin, cos, atan2, minimum, maximum), so that the same code runs three ways:
# on floats with ``math`` (the pure-Python loop), on arrays (B,) with numpy
# (batches), and compiled by numba when it is installed (see
# :func:`scalar_kernel`). Its output is one flat tuple, laid out by the OUT_*
# and LEG_* offsets below, because numba returns flat tuples cheaply.

LEG_VALUES = ("theta", "alpha", "ht0", "ht1", "ht2", "ha0", "ha1", "ha2", "theta_dot", "alpha_dot", "theta_ddot0", "alpha_ddot0")
"""What the kernel returns per leg: angles, the rows h_theta, h_alpha of H, rates, and accelerations at x_ddot = 0."""

OUT_M, OUT_B, OUT_REACH, OUT_SIN_KNEE, OUT_LEGS = 0, 6, 9, 10, 11
"""Offsets in the kernel's output: Mx's 6 entries (m00, m01, m02, m11, m12, m22), b's 3, the smallest
sin(kappa)^2 over the legs (<= 0 or NaN: out of reach), the smallest |sin(alpha - theta)|, then the legs."""

LEG_STRIDE = len(LEG_VALUES)
THETA, ALPHA, H_THETA, H_ALPHA, THETA_DOT, ALPHA_DOT, THETA_DDOT0, ALPHA_DDOT0 = 0, 1, 2, 5, 8, 9, 10, 11


def leg_offset(leg: int, value: int) -> int:
    """Index in the kernel's output of ``value`` (e.g. THETA) of leg 0, 1 or 2."""
    return OUT_LEGS + LEG_STRIDE * leg + value


def _leg(L, slides, b4c, b4s, x_p, z_p, xpd, zpd, gd, gd2):
    """One leg: (sin2, |s|, its 12 LEG_VALUES, then its Mx and b contributions (m00, m01, m11, m12, m22, b0, b1, b2)).

    L holds the leg's constants in LegConstants order.
    """
    l1, l2, u0, ex, eu, ew, sign = L[0], L[1], L[2], L[3], L[4], L[5], L[6]
    A, C, D, g_theta, g_alpha, k2, inv_l1, inv_l2, half_inv_l1 = L[7], L[8], L[9], L[10], L[11], L[12], L[13], L[14], L[15]
    if slides:
        u = u0 + ex * x_p
        w = z_p
    else:
        u = u0 + eu * b4c
        w = z_p + ew * b4s
    r2 = u * u + w * w
    inv_r = 1.0 / sqrt(r2)
    cos_kappa = (k2 + r2) * half_inv_l1 * inv_r
    sin2 = 1.0 - cos_kappa * cos_kappa
    sin_kappa = sign * sqrt(maximum(sin2, 0.0))
    ct = (u * cos_kappa - w * sin_kappa) * inv_r  # cos(phi + sign kappa)
    st = (w * cos_kappa + u * sin_kappa) * inv_r
    ca = (u - l1 * ct) * inv_l2
    sa = (w - l1 * st) * inv_l2
    s = sa * ct - ca * st  # sin(alpha - theta)
    c = ca * ct + sa * st
    inv_s = 1.0 / s
    i1s = inv_l1 * inv_s
    i2s = inv_l2 * inv_s
    Dc = D * c
    Ds = D * s
    if slides:
        # dP/dx columns: du/dx = (ex, 0, 0), dw/dx = (0, 1, 0)
        ht0 = ca * ex * i1s
        ht1 = sa * i1s
        ha0 = -ct * ex * i2s
        ha1 = -st * i2s
        ht2 = ha2 = 0.0
        td = ht0 * xpd + ht1 * zpd
        ad = ha0 * xpd + ha1 * zpd
        uq = wq = 0.0
    else:
        # dP/dx columns: du/dx = (0, 0, -eu b4 sin g), dw/dx = (0, 1, ew b4 cos g)
        du2 = -eu * b4s
        dw2 = ew * b4c
        ht0 = ha0 = 0.0
        ht1 = sa * i1s
        ht2 = (ca * du2 + sa * dw2) * i1s
        ha1 = -st * i2s
        ha2 = -(ct * du2 + st * dw2) * i2s
        td = ht1 * zpd + ht2 * gd
        ad = ha1 * zpd + ha2 * gd
        uq = -eu * b4c * gd2  # the target's acceleration at x_ddot = 0
        wq = -ew * b4s * gd2
    td2 = td * td
    ad2 = ad * ad
    tdd = (ca * uq + sa * wq + l1 * c * td2 + l2 * ad2) * i1s
    add = -(ct * uq + st * wq + l1 * td2 + l2 * c * ad2) * i2s
    Qt = A * tdd + Dc * add - Ds * ad2 + g_theta * ct
    Qa = C * add + Dc * tdd + Ds * td2 + g_alpha * ca
    # A h_t h_t^T + C h_a h_a^T + D c (h_t h_a^T + h_a h_t^T) = h_t P^T + h_a R^T
    P0 = A * ht0 + Dc * ha0
    P1 = A * ht1 + Dc * ha1
    P2 = A * ht2 + Dc * ha2
    R0 = C * ha0 + Dc * ht0
    R1 = C * ha1 + Dc * ht1
    R2 = C * ha2 + Dc * ht2
    return (
        sin2, abs(s),
        atan2(st, ct), atan2(sa, ca), ht0, ht1, ht2, ha0, ha1, ha2, td, ad, tdd, add,
        ht0 * P0 + ha0 * R0, ht0 * P1 + ha0 * R1, ht1 * P1 + ha1 * R1, ht1 * P2 + ha1 * R2, ht2 * P2 + ha2 * R2,
        ht0 * Qt + ha0 * Qa, ht1 * Qt + ha1 * Qa, ht2 * Qt + ha2 * Qa,
    )


def _kernel(legs, b4, m0, Jx, weight, x_p, z_p, gamma, xpd, zpd, gd):
    """The reduced terms at one state (floats) or B states (arrays (B,)): the flat tuple of OUT_* / LEG_*.

    Leg 1 (index SLIDING_LEG - 1) moves with x_p only, legs 2 and 3 with gamma only.
    """
    b4c = b4 * cos(gamma)
    b4s = b4 * sin(gamma)
    gd2 = gd * gd
    a = _leg(legs[0], True, b4c, b4s, x_p, z_p, xpd, zpd, gd, gd2)
    b = _leg(legs[1], False, b4c, b4s, x_p, z_p, xpd, zpd, gd, gd2)
    c = _leg(legs[2], False, b4c, b4s, x_p, z_p, xpd, zpd, gd, gd2)
    return (
        m0 + a[14], a[15], 0.0 * gd, m0 + a[16] + b[16] + c[16], b[17] + c[17], Jx + b[18] + c[18],
        a[19], weight + a[20] + b[20] + c[20], b[21] + c[21],
        minimum(minimum(a[0], b[0]), c[0]), minimum(minimum(a[1], b[1]), c[1]),
        a[2], a[3], a[4], a[5], a[6], a[7], a[8], a[9], a[10], a[11], a[12], a[13],
        b[2], b[3], b[4], b[5], b[6], b[7], b[8], b[9], b[10], b[11], b[12], b[13],
        c[2], c[3], c[4], c[5], c[6], c[7], c[8], c[9], c[10], c[11], c[12], c[13],
    )


def _variant(names: dict):
    """_kernel and _leg with their maths bound to ``names``: the same code objects, other globals."""
    scope = dict(globals(), **names)
    scope["_leg"] = types.FunctionType(_leg.__code__, scope, "_leg")
    return types.FunctionType(_kernel.__code__, scope, "_kernel"), scope


_PYTHON_MATH = {"sqrt": math.sqrt, "sin": math.sin, "cos": math.cos, "atan2": math.atan2, "minimum": min, "maximum": max}
_NUMPY_MATH = {"sqrt": np.sqrt, "sin": np.sin, "cos": np.cos, "atan2": np.arctan2, "minimum": np.minimum, "maximum": np.maximum}

python_kernel, _ = _variant(_PYTHON_MATH)
"""The kernel on Python floats; ``legs`` a tuple of three LegConstants."""

numpy_kernel, _ = _variant(_NUMPY_MATH)
"""The kernel on arrays (B,); ``legs`` LegConstants of arrays, other arguments floats or arrays (B,)."""

_compiled = None


def scalar_kernel(compiled: bool = True):
    """(kernel, legs_argument_of(constants)): numba's compiled kernel when numba is installed, else python_kernel.

    ``compiled=False`` always gives the pure-Python kernel.

    numba compiles the very code of :func:`python_kernel` (about a second,
    once per process, at the first call here). It takes the legs' constants
    as one (3, 16) array, which it unboxes far faster than nested tuples.
    Set RRC_RRS_PIN_PURE_PYTHON=1 to force the pure-Python route.
    """
    global _compiled
    if not compiled:
        return python_kernel, ReducedConstants.legs_tuple
    if _compiled is None:
        _compiled = (python_kernel, ReducedConstants.legs_tuple)
        if not os.environ.get("RRC_RRS_PIN_PURE_PYTHON"):
            try:
                import numba
            except ImportError:
                pass
            else:
                # error_model="numpy": IEEE inf/NaN on a division by zero, as numpy, never an exception.
                jit = numba.njit(error_model="numpy", cache=True)  # cache: a second process loads it from disk
                scope = dict(globals(), **_PYTHON_MATH)
                scope["_leg"] = jit(types.FunctionType(_leg.__code__, scope, "_leg"))
                _compiled = (jit(types.FunctionType(_kernel.__code__, scope, "_kernel")), ReducedConstants.legs_array)
    return _compiled


def evaluate(kc: ReducedConstants, x, xd, ops):
    """Reduced terms at (x, x_dot) in a structured form, scalar (pure Python) or batched (numpy).

    theta_i = phi_i + sign kappa_i is formed through its cosine and sine
    (phi from (u, w) / r, kappa by the law of cosines); alpha's cosine and
    sine are (P_i - C_i) / l2, exact on the closure.

    Args:
        kc: the constants (floats, or arrays (B,)).
        x, xd: (x_p, z_p, gamma) and its rate, each a 3-sequence of floats or of arrays (B,).
        ops: SCALAR or VECTOR.

    Returns:
        (Mx, b, legs, reach): Mx = (m00, m01, m02, m11, m12, m22) and
        b = (b0, b1, b2) (module docstring); legs holds per leg (theta,
        alpha, h_theta, h_alpha, theta_dot, alpha_dot, theta_ddot0,
        alpha_ddot0) with h_theta, h_alpha 3-tuples; reach is the smallest
        sin(kappa)^2 over the legs, <= 0 or NaN where a leg cannot reach,
        and sin_knee the smallest |sin(alpha - theta)|.

    Raises:
        OutOfReach: scalar only, when a leg cannot reach its target or is stretched or folded.
    """
    if ops is SCALAR:
        try:
            out = python_kernel(kc.legs, kc.b4, kc.m0, kc.Jx, kc.weight, *x, *xd)
        except ZeroDivisionError:  # a leg exactly stretched, or out of reach
            raise diagnose(kc, x, xd) from None
        if not (out[OUT_REACH] > 0.0 and out[OUT_SIN_KNEE] >= LEG_SINGULARITY_TOLERANCE):
            raise diagnose(kc, x, xd)
    else:
        out = numpy_kernel(kc.legs, kc.b4, kc.m0, kc.Jx, kc.weight, *x, *xd)
    legs = []
    for i in range(LEGS):
        v = out[leg_offset(i, 0): leg_offset(i, LEG_STRIDE)]
        legs.append((v[THETA], v[ALPHA], v[H_THETA:H_THETA + 3], v[H_ALPHA:H_ALPHA + 3], v[THETA_DOT], v[ALPHA_DOT],
                     v[THETA_DDOT0], v[ALPHA_DDOT0]))
    return out[OUT_M:OUT_M + 6], out[OUT_B:OUT_B + 3], legs, (out[OUT_REACH], out[OUT_SIN_KNEE])


def diagnose(kc: ReducedConstants, x, xd) -> OutOfReach:
    """The OutOfReach naming the first leg that cannot reach, or is stretched or folded, at a scalar state."""
    b4c, b4s = kc.b4 * math.cos(x[2]), kc.b4 * math.sin(x[2])
    for i, L in enumerate(kc.legs):
        try:
            sin2, sin_knee = python_leg(L, i == SLIDING_LEG - 1, b4c, b4s, x[0], x[1], xd[0], xd[1], xd[2], xd[2] ** 2)[:2]
        except ZeroDivisionError:  # exactly singular: s == 0, or r == 0
            sin2, sin_knee = 0.0, float("nan")
        except ValueError:  # math domain error of a non-finite state
            sin2, sin_knee = float("nan"), float("nan")
        if not sin2 > 0.0:  # also NaN
            return OutOfReach(i + 1, sin2, float("nan"))
        if not sin_knee >= LEG_SINGULARITY_TOLERANCE:
            return OutOfReach(i + 1, sin2, sin_knee)
    return OutOfReach(1, float("nan"), float("nan"))  # non-finite state: no single leg to blame


python_leg = types.FunctionType(_leg.__code__, dict(globals(), **_PYTHON_MATH), "_leg")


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
