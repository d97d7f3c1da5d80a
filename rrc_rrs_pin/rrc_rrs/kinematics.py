"""Closed-form kinematics of the 2-RRC/1-RRS manipulator (Eq. 4-15).

Conventions (SPEC.md): the platform pose is x = (x_p, z_p, gamma) [m, m, rad].
Each leg i is a planar 2R chain; in its plane, u is the horizontal axis (+X for
leg 1, +Y for legs 2, 3) and w = Z. Its target, the platform point P_i, is
(Eq. 10-12)

    leg 1: u = x_p + b3 - b1,        w = z_p
    leg 2: u = b4 cos(gamma) - b2,   w = z_p + b4 sin(gamma)
    leg 3: u = b2 - b4 cos(gamma),   w = z_p - b4 sin(gamma)

and the leg reaches it with u = l1 cos(theta) + l2 cos(alpha),
w = l1 sin(theta) + l2 sin(alpha), theta and alpha being the absolute angles
of its two links.

Velocity map. With n_alpha = (cos alpha, sin alpha) and the leg Jacobian
dP/dx = E_i (2x3), dotting the leg's velocity with n_alpha removes alpha_dot:

    l1 sin(alpha - theta) theta_dot = n_alpha . E_i x_dot,

i.e. Jq theta_dot = Jx x_dot with Jq = diag(l_i1 sin(alpha_i - theta_i)) and
Jx rows n_alpha^T E_i. Jq singular: a leg stretched or folded; Jx singular:
the platform is not held by the actuators (a direct-kinematics singularity).
Every map here is analytic and vectorised over samples: arrays of shape (3,)
or (N, 3) in, the same leading shape out.

Forward kinematics is closed form too: :func:`assembly_modes` finds every
platform pose that a theta assembles into, with the working mode of each, and
:func:`forward_kinematics` returns the one in the requested mode or raises.

The motion of a trajectory is solved once, by :func:`motion` (or
:func:`tree_motion`), into a :class:`TreeMotion`: q, v, a and the velocity
basis G of the Pinocchio tree, with the legs' angles, the poses and the mode.
That object is what the dynamics and the analysis take.
"""

from __future__ import annotations

import dataclasses
import weakref

import numpy as np
import pinocchio as pin

from ..closedloop import Motion, closure_residual
from ..errors import ClosureError, ParameterError, SingularConfigurationError, UnreachablePoseError, WorkingModeError
from .model import RrcRrsMechanism
from .parameters import Parameters
from .working_modes import PAPER_MODE, Knee, WorkingMode

LEG_SINGULARITY_TOLERANCE = 1e-6
"""|sin(alpha_i - theta_i)| below this is a stretched or folded leg [-]."""

DIRECT_SINGULARITY_TOLERANCE = 1e-6
"""|det Jx| / b4 below this is a direct-kinematics singularity [-]."""

CENTRE_POSE = np.array([0.0, 0.24, 0.0])
"""A pose mid-way along the paper's trajectory (x_p, z_p, gamma) [m, m, rad]."""


def _leg_lengths(params: Parameters) -> tuple[np.ndarray, np.ndarray]:
    l1 = np.array([params.l11, params.l21, params.l31])
    l2 = np.array([params.l12, params.l22, params.l32])
    return l1, l2


def _as_samples(x) -> tuple[np.ndarray, bool]:
    x = np.asarray(x, dtype=float)
    if x.shape[-1:] != (3,) or x.ndim > 2:
        raise ParameterError(f"expected a pose-like array of shape (3,) or (N, 3), got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ParameterError("pose-like input contains NaN or infinity")
    return np.atleast_2d(x), x.ndim == 1


def _pose_text(pose: np.ndarray) -> str:
    return "(x_p, z_p, gamma) = ({:.6g}, {:.6g}, {:.6g})".format(*pose)


def leg_targets(params: Parameters, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Leg-plane coordinates (u, w) of each leg's target P_i (Eq. 10-12), each (N, 3) [m]."""
    x, z, g = pose[:, 0], pose[:, 1], pose[:, 2]
    c, s = np.cos(g), np.sin(g)
    b4 = params.b4
    u = np.stack([x + params.b3 - params.b1, b4 * c - params.b2, params.b2 - b4 * c], axis=1)
    w = np.stack([z, z + b4 * s, z - b4 * s], axis=1)
    return u, w


def _target_rates(params: Parameters, pose: np.ndarray, xd: np.ndarray, xdd: np.ndarray | None = None):
    """Rates (u_dot, w_dot) of the legs' targets, and their accelerations if ``xdd`` is given, each (N, 3).

    Written out from Eq. 10-12 rather than as a product with the sparse
    Jacobian dP/dx: only gamma enters non-linearly.
    """
    g = pose[:, 2]
    b4c, b4s = params.b4 * np.cos(g), params.b4 * np.sin(g)
    x_dot, z_dot, g_dot = xd[:, 0], xd[:, 1], xd[:, 2]
    u_dot = np.stack([x_dot, -b4s * g_dot, b4s * g_dot], axis=1)
    w_dot = np.stack([z_dot, z_dot + b4c * g_dot, z_dot - b4c * g_dot], axis=1)
    if xdd is None:
        return u_dot, w_dot
    x_ddot, z_ddot, g_ddot = xdd[:, 0], xdd[:, 1], xdd[:, 2]
    du = b4c * g_dot**2 + b4s * g_ddot
    dw = b4c * g_ddot - b4s * g_dot**2
    u_ddot = np.stack([x_ddot, -du, du], axis=1)
    w_ddot = np.stack([z_ddot, z_ddot + dw, z_ddot - dw], axis=1)
    return u_dot, w_dot, u_ddot, w_ddot


def solve_legs(params: Parameters, pose, mode: WorkingMode = PAPER_MODE) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form inverse kinematics of the three legs (Eq. 13-15, corrected).

    theta_i = phi_i -+ kappa_i with phi_i = atan2(w_i, u_i) and kappa_i the
    law-of-cosines angle at B_i, the sign chosen by ``mode``; then
    alpha_i = atan2(w_i - l1 sin theta_i, u_i - l1 cos theta_i). This departs
    from the printed Eq. 13, whose sign gives -theta_1, and its "arctan" for
    alpha_i, which must be quadrant-correct.

    Args:
        params: the mechanism's parameters.
        pose: (x_p, z_p, gamma), shape (3,) or (N, 3) [m, m, rad].
        mode: the working mode.

    Returns:
        (theta, alpha), each of the pose's shape [rad].

    Raises:
        UnreachablePoseError: a leg's target is out of its reach.
        SingularConfigurationError: a leg is stretched or folded.
    """
    pose, single = _as_samples(pose)
    legs = _Legs.solve(params, pose, mode)
    return (legs.theta[0], legs.alpha[0]) if single else (legs.theta, legs.alpha)


@dataclasses.dataclass(frozen=True)
class LegGeometry:
    """The legs' closed-form inverse kinematics at N poses, before any check, each (N, 3).

    The one leg solver of the package: :func:`solve_legs` (which raises at
    an unreachable or singular leg) and ``singularity.indicators`` (which
    maps how far each leg is from that) both read it. The scalar kernel of
    ``_reduced_terms`` writes the same formulas out in scalar maths for
    numba, and ``tests/oracles/lagrange.py`` keeps its own on purpose, as an
    independent route.

    Attributes:
        u, w: each leg's target in its plane (Eq. 10-12) [m].
        r: the target's distance from the base joint B_i [m].
        excess: how far r lies outside the leg's annulus [|l1 - l2|, l1 + l2]
            (> 0: out of reach) [m].
        theta, alpha: the proximal and distal links' angles [rad]; where a
            leg cannot reach, those of the nearest boundary of its annulus.
        cos_theta, sin_theta, cos_alpha, sin_alpha: their cosines and sines.
        sin_knee: sin(alpha - theta), signed [-]; 0 at a stretched or folded leg.
    """

    u: np.ndarray
    w: np.ndarray
    r: np.ndarray
    excess: np.ndarray
    theta: np.ndarray
    alpha: np.ndarray
    cos_theta: np.ndarray
    sin_theta: np.ndarray
    cos_alpha: np.ndarray
    sin_alpha: np.ndarray
    sin_knee: np.ndarray


def leg_geometry(params: Parameters, pose: np.ndarray, mode: WorkingMode) -> LegGeometry:
    """:class:`LegGeometry` of (N, 3) poses (Eq. 13-15, corrected; see :func:`solve_legs`); never raises.

    The distal link's direction comes from C_i P_i itself, so alpha's cosine
    and sine cost no trigonometry.
    """
    l1, l2 = _leg_lengths(params)
    u, w = leg_targets(params, pose)
    r = np.hypot(u, w)
    excess = np.maximum(r - (l1 + l2), np.abs(l1 - l2) - r)
    with np.errstate(divide="ignore", invalid="ignore"):
        cos_kappa = np.clip((l1**2 + r**2 - l2**2) / (2 * l1 * r), -1.0, 1.0)
        kappa = np.arccos(np.where(r > 0, cos_kappa, 1.0))
        sign = np.array([knee.kappa_sign for knee in WorkingMode.of(mode)])
        theta = np.arctan2(w, u) + sign * kappa
        cos_theta, sin_theta = np.cos(theta), np.sin(theta)
        du, dw = u - l1 * cos_theta, w - l1 * sin_theta  # C_i P_i, of length l2
        alpha = np.arctan2(dw, du)
        length = np.hypot(du, dw)
        cos_alpha, sin_alpha = du / length, dw / length
    sin_knee = sin_alpha * cos_theta - cos_alpha * sin_theta
    return LegGeometry(u, w, r, excess, theta, alpha, cos_theta, sin_theta, cos_alpha, sin_alpha, sin_knee)


def _solve_legs(params: Parameters, pose: np.ndarray, mode: WorkingMode) -> LegGeometry:
    """:func:`leg_geometry`, checked as :func:`solve_legs` checks it.

    Raises:
        UnreachablePoseError, SingularConfigurationError: as :func:`solve_legs`.
    """
    legs = leg_geometry(params, pose, mode)
    l1, l2 = _leg_lengths(params)
    outer, inner = l1 + l2, np.abs(l1 - l2)
    if np.any(legs.excess > 0):
        k, leg = np.argwhere(legs.excess > 0)[0]
        r = legs.r[k, leg]
        limit = f"the leg reaches at most {outer[leg]:.6g} m" if r > outer[leg] else f"the leg reaches no closer than {inner[leg]:.6g} m"
        raise UnreachablePoseError(
            f"leg {leg + 1} cannot reach {_pose_text(pose[k])}: needs {r:.6g} m, {limit}",
            leg=leg + 1, pose=pose[k], excess=legs.excess[k, leg], index=int(k),
        )
    sin_knee = np.abs(legs.sin_knee)  # |sin(alpha - theta)|
    if np.any(sin_knee < LEG_SINGULARITY_TOLERANCE) or np.any(legs.r == 0):
        k, leg = np.argwhere((sin_knee < LEG_SINGULARITY_TOLERANCE) | (legs.r == 0))[0]
        state = "stretched" if legs.r[k, leg] > 0.5 * outer[leg] else "folded"
        raise SingularConfigurationError(
            f"leg {leg + 1} is {state} at {_pose_text(pose[k])}: |sin(alpha - theta)| = {sin_knee[k, leg]:.3g} "
            f"< {LEG_SINGULARITY_TOLERANCE:g}; its joint rates are unbounded there"
        )
    return legs


@dataclasses.dataclass(frozen=True)
class LegMotion:
    """Angles, rates and accelerations of the legs' links, each (N, 3) [rad, rad/s, rad/s^2].

    theta_i is link B_iC_i's angle (the actuator), alpha_i link C_iP_i's.
    """

    theta: np.ndarray
    alpha: np.ndarray
    theta_dot: np.ndarray
    alpha_dot: np.ndarray
    theta_ddot: np.ndarray
    alpha_ddot: np.ndarray


@dataclasses.dataclass(frozen=True)
class _Legs(LegGeometry):
    """One checked solve of the legs, and what every rate map needs from it, each (N, 3)."""

    c: np.ndarray = None  # cos(alpha - theta)
    l1: np.ndarray = None
    l2: np.ndarray = None

    @property
    def s(self) -> np.ndarray:
        """sin(alpha - theta), nonzero (checked)."""
        return self.sin_knee

    @classmethod
    def solve(cls, params: Parameters, pose: np.ndarray, mode: WorkingMode) -> _Legs:
        legs = _solve_legs(params, pose, mode)
        l1, l2 = _leg_lengths(params)
        fields = {f.name: getattr(legs, f.name) for f in dataclasses.fields(LegGeometry)}
        # cos(alpha - theta) by the angle-difference identity: no more trigonometry.
        return cls(**fields, c=legs.cos_alpha * legs.cos_theta + legs.sin_alpha * legs.sin_theta, l1=l1, l2=l2)

    def rates(self, u_dot, w_dot):
        """(theta_dot, alpha_dot) from the targets' rates: projections on n_alpha and n_theta."""
        theta_dot = (self.cos_alpha * u_dot + self.sin_alpha * w_dot) / (self.l1 * self.s)
        alpha_dot = -(self.cos_theta * u_dot + self.sin_theta * w_dot) / (self.l2 * self.s)
        return theta_dot, alpha_dot

    def accelerations(self, u_ddot, w_ddot, theta_dot, alpha_dot):
        """(theta_ddot, alpha_ddot) from the targets' accelerations and the links' rates."""
        l1, l2, s, c = self.l1, self.l2, self.s, self.c
        theta_ddot = (self.cos_alpha * u_ddot + self.sin_alpha * w_ddot + l1 * c * theta_dot**2 + l2 * alpha_dot**2) / (l1 * s)
        alpha_ddot = -(self.cos_theta * u_ddot + self.sin_theta * w_ddot + l1 * theta_dot**2 + l2 * c * alpha_dot**2) / (l2 * s)
        return theta_ddot, alpha_ddot


def leg_motion(
    params: Parameters, pose, pose_dot, pose_ddot, mode: WorkingMode = PAPER_MODE
) -> LegMotion:
    """Inverse velocity and acceleration maps: the platform's motion -> the links' motion.

    With e_i = (u_i, w_i) the leg's target, e_dot and e_ddot follow from
    x_dot and x_ddot (Eq. 10-12 differentiated). Projecting the leg's
    kinematics on n_alpha = (cos alpha, sin alpha) and n_theta:

        l1 s theta_dot = n_alpha . e_dot,   l2 s alpha_dot = -n_theta . e_dot,
        l1 s theta_ddot = n_alpha . e_ddot + l1 c theta_dot^2 + l2 alpha_dot^2,
        l2 s alpha_ddot = -(n_theta . e_ddot + l1 theta_dot^2 + l2 c alpha_dot^2),

    with s, c = sin, cos(alpha - theta).

    Args:
        params: the parameters.
        pose, pose_dot, pose_ddot: x, x_dot, x_ddot, shape (3,) or (N, 3).
        mode: the working mode.
    """
    x, single = _as_samples(pose)
    xd, _ = _as_samples(pose_dot)
    xdd, _ = _as_samples(pose_ddot)
    legs = _Legs.solve(params, x, mode)
    return _leg_motion(params, legs, x, xd, xdd, single)


def _leg_motion(params, legs: _Legs, x, xd, xdd, single=False) -> LegMotion:
    u_dot, w_dot, u_ddot, w_ddot = _target_rates(params, x, xd, xdd)
    theta_dot, alpha_dot = legs.rates(u_dot, w_dot)
    theta_ddot, alpha_ddot = legs.accelerations(u_ddot, w_ddot, theta_dot, alpha_dot)
    fields = (legs.theta, legs.alpha, theta_dot, alpha_dot, theta_ddot, alpha_ddot)
    return LegMotion(*(f[0] for f in fields)) if single else LegMotion(*fields)


def _direct_inverse(params: Parameters, legs: _Legs, pose: np.ndarray) -> np.ndarray:
    """Jx^-1, shape (N, 3, 3), where Jx has rows n_alpha^T dP_i/dx: Jx x_dot = diag(l1 s) theta_dot.

    Jx = [[a, b, 0], [0, p, r], [0, m, n]] (legs 2 and 3 do not see x_p), so
    its inverse is written out: the 2x2 block of legs 2, 3 gives (z_p, gamma),
    then leg 1 gives x_p. No batched LAPACK call, and det Jx = a (p n - r m).

    Raises:
        SingularConfigurationError: where det Jx vanishes (a direct-kinematics singularity).
    """
    g = pose[:, 2]
    b4 = params.b4
    a, b = legs.cos_alpha[:, 0], legs.sin_alpha[:, 0]
    p, r = legs.sin_alpha[:, 1], b4 * np.sin(legs.alpha[:, 1] - g)
    m, n = legs.sin_alpha[:, 2], -b4 * np.sin(legs.alpha[:, 2] - g)
    # det Jx = -b4 cos(alpha1) [sin(alpha2) sin(alpha3 - gamma) + sin(alpha3) sin(alpha2 - gamma)]
    block = p * n - r * m
    det = a * block
    bad = np.abs(det) / b4 < DIRECT_SINGULARITY_TOLERANCE
    if np.any(bad):
        k = int(np.argmax(bad))
        raise SingularConfigurationError(
            f"direct-kinematics singularity at {_pose_text(pose[k])}: |det Jx| / b4 = {abs(det[k]) / b4:.3g} "
            f"< {DIRECT_SINGULARITY_TOLERANCE:g}; the actuators do not hold the platform there"
        )
    inverse = np.zeros((len(pose), 3, 3))
    inverse[:, 1, 1], inverse[:, 1, 2] = n / block, -r / block
    inverse[:, 2, 1], inverse[:, 2, 2] = -m / block, p / block
    inverse[:, 0, 0] = 1.0 / a
    inverse[:, 0, 1:] = -(b / a)[:, None] * inverse[:, 1, 1:]
    return inverse


def _pose_jacobian(params: Parameters, legs: _Legs, pose: np.ndarray) -> np.ndarray:
    """K = Jx^-1 diag(l1 s), shape (N, 3, 3)."""
    return _direct_inverse(params, legs, pose) * (legs.l1 * legs.s)[:, None, :]


def pose_jacobian(params: Parameters, pose, mode: WorkingMode = PAPER_MODE) -> np.ndarray:
    """K = dx/dtheta, shape (3, 3) or (N, 3, 3): x_dot = K theta_dot (x = (x_p, z_p, gamma)).

    Raises:
        SingularConfigurationError: at a leg or direct-kinematics singularity.
    """
    x, single = _as_samples(pose)
    K = _pose_jacobian(params, _Legs.solve(params, x, mode), x)
    return K[0] if single else K


def platform_rates(params: Parameters, pose, theta_dot, mode: WorkingMode = PAPER_MODE) -> np.ndarray:
    """Forward velocity map: theta_dot -> x_dot = (x_p_dot, z_p_dot, gamma_dot)."""
    x, single = _as_samples(pose)
    td, _ = _as_samples(theta_dot)
    xd = np.einsum("nij,nj->ni", pose_jacobian(params, x, mode), td)
    return xd[0] if single else xd


def platform_accelerations(params: Parameters, pose, pose_dot, theta_ddot, mode: WorkingMode = PAPER_MODE) -> np.ndarray:
    """Forward acceleration map: (x, x_dot, theta_ddot) -> x_ddot.

    The acceleration equations above are linear in x_ddot. Taking them at
    x_ddot = 0 gives the quadratic part theta_ddot_0, and then
    Jx x_ddot = diag(l1 s) (theta_ddot - theta_ddot_0).
    """
    x, single = _as_samples(pose)
    xd, _ = _as_samples(pose_dot)
    tdd, _ = _as_samples(theta_ddot)
    legs = _Legs.solve(params, x, mode)
    inverse = _direct_inverse(params, legs, x)
    quadratic = _leg_motion(params, legs, x, xd, np.zeros_like(xd)).theta_ddot
    xdd = np.einsum("nij,nj->ni", inverse, legs.l1 * legs.s * (tdd - quadratic))
    return xdd[0] if single else xdd


# --- The tree's coordinates -------------------------------------------------
# The URDF's joints in terms of the closed form (see rrc_rrs_pin/urdf.py). The
# map is linear in (theta, alpha, x_p, gamma), so the same table turns rates
# into v and accelerations into a.
TREE_COORDINATES = {
    "leg1_hip": lambda th, al, x: th[:, 0],
    "leg1_knee": lambda th, al, x: al[:, 0] - th[:, 0],
    "leg2_hip": lambda th, al, x: th[:, 1],
    "leg2_knee": lambda th, al, x: al[:, 1] - th[:, 1],
    "leg2_slide": lambda th, al, x: x[:, 0],
    "leg2_roll": lambda th, al, x: x[:, 2] - al[:, 1],
    "leg3_hip": lambda th, al, x: th[:, 2],
    "leg3_knee": lambda th, al, x: al[:, 2] - th[:, 2],
    "leg3_slide": lambda th, al, x: x[:, 0],
    "leg3_roll": lambda th, al, x: x[:, 2] - al[:, 2],
}


_TREE_INDICES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _tree_indices(mech: RrcRrsMechanism) -> tuple[int, ...]:
    """The q index of each joint of TREE_COORDINATES, looked up once per mechanism."""
    indices = _TREE_INDICES.get(mech)
    if indices is None:
        indices = _TREE_INDICES[mech] = tuple(mech.joint_index_q(name) for name in TREE_COORDINATES)
    return indices


def _tree_array(mech: RrcRrsMechanism, th: np.ndarray, al: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The tree map on arrays (N, 3, ...) -> (N, nq, ...); trailing axes ride along (e.g. G's columns)."""
    out = np.zeros((len(th), mech.model.nq) + th.shape[2:])
    for index, value in zip(_tree_indices(mech), TREE_COORDINATES.values()):
        out[:, index] = value(th, al, x)
    return out


def tree_vector(mech: RrcRrsMechanism, theta, alpha, pose) -> np.ndarray:
    """Assemble q (or v, or a) of the tree from theta, alpha and the pose (or their derivatives).

    Args:
        theta, alpha, pose: shape (3,) or (N, 3) each.

    Returns:
        shape (nq,) or (N, nq); nq = nv = 10 here, as every joint is 1-DOF.
    """
    single = np.asarray(theta).ndim == 1
    th, al, x = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (theta, alpha, pose))
    out = _tree_array(mech, th, al, x)
    return out[0] if single else out


@dataclasses.dataclass(frozen=True)
class InverseKinematics:
    """Closed-form IK of a pose or of N poses.

    Attributes:
        pose: (x_p, z_p, gamma), shape (3,) or (N, 3).
        theta: actuator angles theta_i, same shape [rad].
        alpha: distal link angles alpha_i, same shape [rad].
        q: the tree configuration, shape (nq,) or (N, nq).
        mode: the working mode.
    """

    pose: np.ndarray
    theta: np.ndarray
    alpha: np.ndarray
    q: np.ndarray
    mode: WorkingMode


def inverse_kinematics(mech: RrcRrsMechanism, pose, mode: WorkingMode = PAPER_MODE) -> InverseKinematics:
    """Platform pose(s) -> theta, alpha and the full tree configuration q (Eq. 13-15).

    Raises:
        UnreachablePoseError, SingularConfigurationError: see :func:`solve_legs`.
    """
    pose, mode = np.asarray(pose, dtype=float), WorkingMode.of(mode)
    theta, alpha = solve_legs(mech.params, pose, mode)
    return InverseKinematics(pose, theta, alpha, tree_vector(mech, theta, alpha, pose), mode)


@dataclasses.dataclass(frozen=True)
class TreeMotion(Motion):
    """The mechanism's motion along N samples, solved once: what the dynamics and analysis take.

    The generic layer's :class:`~rrc_rrs_pin.closedloop.Motion` (q, v, a, G,
    t), from the closed form, with the legs, pose and working mode; it has no
    internal modes and no closure Jacobians.

    Attributes:
        q, v, a: the tree's configuration, velocity and acceleration, shape (N, nv) each.
        G: the velocity basis, shape (N, nv, 3): v = G theta_dot, J_c G = 0, S G = I.
        legs: the links' angles, rates and accelerations (theta, alpha, ...), (N, 3) each.
        pose: the platform pose (x_p, z_p, gamma) at each sample, shape (N, 3) [m, m, rad].
        mode: the working mode the motion was solved in.
        t: the samples' times, shape (N,) [s], when known (keyword).
    """

    legs: LegMotion
    pose: np.ndarray
    mode: WorkingMode

    @property
    def theta(self) -> np.ndarray:
        """Actuator angles, shape (N, 3) [rad]."""
        return self.legs.theta

    @property
    def theta_dot(self) -> np.ndarray:
        """Actuator rates, shape (N, 3) [rad/s]."""
        return self.legs.theta_dot

    @property
    def theta_ddot(self) -> np.ndarray:
        """Actuator accelerations, shape (N, 3) [rad/s^2]."""
        return self.legs.theta_ddot

    def _sliced(self, index) -> dict:
        legs = LegMotion(*(getattr(self.legs, f.name)[index] for f in dataclasses.fields(LegMotion)))
        return super()._sliced(index) | {"legs": legs, "pose": self.pose[index]}


def _velocity_basis(mech: RrcRrsMechanism, legs: _Legs, pose: np.ndarray) -> np.ndarray:
    """G, shape (N, nv, 3): column j is the tree velocity of theta_dot = e_j, all three at once.

    x_dot = K e_j, the legs' targets move with it (Eq. 10-12 differentiated),
    alpha_dot follows, and the tree map assembles v; the column index j rides
    along as a trailing axis.
    """
    K = _pose_jacobian(mech.params, legs, pose)  # (N, pose, j)
    g = pose[:, 2, None]
    b4c, b4s = mech.params.b4 * np.cos(g), mech.params.b4 * np.sin(g)
    x_dot, z_dot, g_dot = K[:, 0], K[:, 1], K[:, 2]  # (N, j) each
    u_dot = np.stack([x_dot, -b4s * g_dot, b4s * g_dot], axis=1)  # (N, leg, j)
    w_dot = np.stack([z_dot, z_dot + b4c * g_dot, z_dot - b4c * g_dot], axis=1)
    # l2 s alpha_dot = -n_theta . e_dot, each leg's factors broadcast over the columns j.
    alpha_dot = -(legs.cos_theta[..., None] * u_dot + legs.sin_theta[..., None] * w_dot) / (legs.l2 * legs.s)[..., None]
    theta_dot = np.broadcast_to(np.eye(3), alpha_dot.shape)
    return _tree_array(mech, theta_dot, alpha_dot, K)


def closed_form_velocity_basis(mech: RrcRrsMechanism, pose, mode: WorkingMode = PAPER_MODE) -> np.ndarray:
    """Analytic G = dv/dtheta_dot at platform poses, shape (nv, 3) or (N, nv, 3).

    Column j is the tree velocity when theta_dot = e_j: x_dot = K e_j, the
    legs' rates follow from x_dot, and the tree map assembles v. It equals the
    generic, numerical basis that the closed-loop layer builds from J_c.

    Raises:
        UnreachablePoseError, SingularConfigurationError: as :func:`pose_jacobian`.
    """
    x, single = _as_samples(pose)
    G = _velocity_basis(mech, _Legs.solve(mech.params, x, mode), x)
    return G[0] if single else G


def tree_motion(mech: RrcRrsMechanism, pose, pose_dot, pose_ddot, mode: WorkingMode = PAPER_MODE, t=None) -> TreeMotion:
    """q, v, a and G of the tree along N platform samples, all analytic and vectorised.

    Args:
        mech: the 2-RRC/1-RRS mechanism.
        pose, pose_dot, pose_ddot: x, x_dot, x_ddot, shape (3,) or (N, 3) each.
        mode: the working mode.
        t: the samples' times, shape (N,) [s], kept in the result.

    Raises:
        UnreachablePoseError: a sample is out of reach (its ``index`` says which).
        SingularConfigurationError: a leg or direct-kinematics singularity.
    """
    x, xd, xdd = (_as_samples(a)[0] for a in (pose, pose_dot, pose_ddot))
    mode = WorkingMode.of(mode)
    legs = _Legs.solve(mech.params, x, mode)
    motion = _leg_motion(mech.params, legs, x, xd, xdd)
    q = tree_vector(mech, motion.theta, motion.alpha, x)
    v = tree_vector(mech, motion.theta_dot, motion.alpha_dot, xd)
    a = tree_vector(mech, motion.theta_ddot, motion.alpha_ddot, xdd)
    times = None if t is None else np.atleast_1d(np.asarray(t, dtype=float))
    return TreeMotion(q, v, a, _velocity_basis(mech, legs, x), motion, x, mode, t=times)


def motion(mech: RrcRrsMechanism, samples, mode: WorkingMode = PAPER_MODE) -> TreeMotion:
    """The tree's motion along sampled platform motion (a ``trajectory.PoseSamples``).

    The one place the closed-form kinematics of a trajectory is solved: pass
    the result (or slices of it) to the dynamics and the analysis rather than
    solving again.

    Raises:
        UnreachablePoseError: a sample is out of reach; the message and the
            error's ``time`` and ``index`` say which.
        SingularConfigurationError: a leg or direct-kinematics singularity.
    """
    try:
        return tree_motion(mech, samples.pose, samples.pose_dot, samples.pose_ddot, mode, t=samples.t)
    except UnreachablePoseError as error:
        time = float(np.atleast_1d(samples.t)[error.index])
        raise UnreachablePoseError(
            f"the trajectory leaves the workspace at t = {time:.4g} s: {error}",
            leg=error.leg, pose=error.pose, excess=error.excess, time=time, index=error.index,
        ) from None


def trajectory_state(mech: RrcRrsMechanism, trajectory, t: float, mode: WorkingMode = PAPER_MODE) -> tuple[np.ndarray, np.ndarray]:
    """The tree state (q, v) on ``trajectory`` at time ``t`` [s]: a simulation's consistent start."""
    state = motion(mech, trajectory.sample([t]), mode)
    return state.q[0], state.v[0]


# --- Forward kinematics -----------------------------------------------------
# With the hip angles fixed, each knee C_i is fixed, and each leg says that its
# target P_i lies on a circle of radius l_i2 about C_i. Legs 2 and 3 involve
# (z_p, gamma) only: for each gamma, each gives z_p by one square root (two
# branches), so their common solutions are the roots of a function of gamma
# alone, bracketed on a grid. Leg 1 then gives x_p by one more square root.
# Newton on the three circle equations polishes every bracket, so every
# assembly of the platform is found, each with the working mode its knees take.

FK_SCAN_POINTS = 2048
"""Grid points in gamma over one turn used to bracket the assemblies (a step of 0.18 deg).

Measured against a 16384-point grid over 1500 random theta: 2048 points miss
no regular assembly (they miss 2 of the 6652, both with a leg folded); 1024 points miss
2 regular ones, 512 points 8.
"""

FK_SEED_SPREAD = 1e-2
"""Least half-distance of the two x_p seeds of a bracket, in units of l12 [-]."""

FK_TOLERANCE = 1e-12
"""Largest residual of the circle equations of an accepted assembly [m]."""

FK_ROUNDING = 1e-16
"""Circle residual at which Newton stops: rounding of lengths near 0.2 m [m]."""

FK_BRANCH_TOLERANCE = 1e-9
"""Largest |IK(pose, mode).theta - theta| (wrapped) of an assembly in ``mode`` [rad]."""

FK_DUPLICATE_TOLERANCE = 1e-8
"""Assemblies closer than this (in x_p, z_p [m] and b4 gamma [m]) are one [m]."""


@dataclasses.dataclass(frozen=True)
class AssemblyModes:
    """Every platform pose that a set of actuator angles assembles into.

    Attributes:
        theta: the actuator angles, shape (3,) [rad].
        poses: the assemblies (x_p, z_p, gamma), shape (K, 3) [m, m, rad],
            gamma in (-pi, pi].
        modes: the working mode of each assembly, length K.
        singular: where a leg is stretched or folded, shape (K,) bool; such
            an assembly lies between two modes, so its mode means little.
        iterations: Newton iterations that polished each one, shape (K,).
    """

    theta: np.ndarray
    poses: np.ndarray
    modes: tuple[WorkingMode, ...]
    singular: np.ndarray
    iterations: np.ndarray

    def in_mode(self, mode: WorkingMode) -> np.ndarray:
        """Indices of the regular (not singular) assemblies in ``mode``, shape (k,)."""
        return np.array([k for k, m in enumerate(self.modes) if m == mode and not self.singular[k]], dtype=int)

    @property
    def regular_modes(self) -> tuple[str, ...]:
        """Names of the modes of the regular assemblies, sorted, each once."""
        return tuple(sorted({m.name for m, bad in zip(self.modes, self.singular) if not bad}))


def _knees(params: Parameters, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Leg-plane coordinates (u, w) of the knees C_i for hip angles theta, each (3,) [m]."""
    l1, _ = _leg_lengths(params)
    return l1 * np.cos(theta), l1 * np.sin(theta)


def _newton_step(params: Parameters, pose: np.ndarray, knee_u, knee_w) -> tuple[np.ndarray, np.ndarray]:
    """Residuals of the circle equations, shape (K, 3) [m], and the Newton step on the pose, (K, 3).

    Leg i's equation is F_i = (|P_i - C_i|^2 - l_i2^2) / (2 l_i2). Its Jacobian
    in (x_p, z_p, gamma) has the pattern [[a, b, 0], [0, b, c], [0, b, c]]:
    legs 2 and 3 fix (z_p, gamma), a 2x2 solve, then leg 1 gives x_p. Where it
    is singular the step is not finite, and the seed drops out.
    """
    _, l2 = _leg_lengths(params)
    u, w = leg_targets(params, pose)
    du, dw = u - knee_u, w - knee_w
    F = (du**2 + dw**2 - l2**2) / (2 * l2)
    g = pose[:, 2]
    b4c, b4s = params.b4 * np.cos(g), params.b4 * np.sin(g)
    # d(u, w)/d(x_p, z_p, gamma) of each target (Eq. 10-12 differentiated), over l_i2.
    a0, b = du[:, 0] / l2[0], dw / l2
    c1 = (dw[:, 1] * b4c - du[:, 1] * b4s) / l2[1]
    c2 = (du[:, 2] * b4s - dw[:, 2] * b4c) / l2[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        det = b[:, 1] * c2 - c1 * b[:, 2]
        dz = (F[:, 1] * c2 - c1 * F[:, 2]) / det
        dg = (b[:, 1] * F[:, 2] - b[:, 2] * F[:, 1]) / det
        dx = (F[:, 0] - b[:, 0] * dz) / a0
    return F, np.column_stack([dx, dz, dg])


def _leg2_heights(params: Parameters, knee_u, knee_w, gamma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """z_p that puts P_2 on leg 2's circle, for each gamma: both roots (2, n) [m], and where they are real (n,)."""
    _, l2 = _leg_lengths(params)
    h = l2[1] ** 2 - (params.b4 * np.cos(gamma) - params.b2 - knee_u[1]) ** 2  # (z_p + b4 s - C2w)^2 = h
    z = knee_w[1] - params.b4 * np.sin(gamma) + np.array([[1.0], [-1.0]]) * np.sqrt(np.maximum(h, 0.0))
    return z, h >= 0


def _assembly_seeds(params: Parameters, knee_u: np.ndarray, knee_w: np.ndarray) -> np.ndarray:
    """Approximate assemblies, shape (K, 3): brackets and near-roots of the gamma function."""
    _, l2 = _leg_lengths(params)
    b2, b4 = params.b2, params.b4
    gamma = np.linspace(-np.pi, np.pi, FK_SCAN_POINTS, endpoint=False)
    z2, real2 = _leg2_heights(params, knee_u, knee_w, gamma)
    h3 = l2[2] ** 2 - (b2 - b4 * np.cos(gamma) - knee_u[2]) ** 2  # leg 3: (z_p - b4 s - C3w)^2 = h3
    z3 = knee_w[2] + b4 * np.sin(gamma) + np.array([[1.0], [-1.0]]) * np.sqrt(np.maximum(h3, 0.0))
    f = (z2[:, None, :] - z3[None, :, :]).reshape(4, -1)  # the four branch pairs, leg 2's first, (4, n)
    valid = np.broadcast_to(real2 & (h3 >= 0), f.shape)
    size = np.where(valid, np.abs(f), np.inf)
    after = np.roll(f, -1, axis=1)  # gamma is periodic
    crossing = valid & np.roll(valid, -1, axis=1) & (np.sign(f) != np.sign(after))
    # A root at a tangency, or between the last valid grid point and the end of
    # a branch, changes no sign; a local minimum of |f| still seeds it.
    minimum = valid & (size <= np.roll(size, 1, axis=1)) & (size <= np.roll(size, -1, axis=1))
    pair, k = np.nonzero(crossing | minimum)
    step = 2 * np.pi / FK_SCAN_POINTS
    g = gamma[k]
    c = crossing[pair, k]  # a sign change: interpolate the root linearly within its step
    g[c] -= f[pair[c], k[c]] * step / (after[pair[c], k[c]] - f[pair[c], k[c]])
    z = _leg2_heights(params, knee_u, knee_w, g)[0][pair // 2, np.arange(len(g))]
    # Leg 1: (x_p + b3 - b1 - C1u)^2 + (z_p - C1w)^2 = l12^2, two roots in x_p.
    # Where the seed's z_p lies at (or, being approximate, beyond) leg 1's reach,
    # the two roots meet at the tangent point, where the equation has no slope
    # in x_p and Newton cannot start: keep the seeds a little apart.
    root = np.maximum(np.sqrt(np.maximum(l2[0] ** 2 - (z - knee_w[0]) ** 2, 0.0)), FK_SEED_SPREAD * l2[0])
    x = knee_u[0] - params.b3 + params.b1 + np.stack([root, -root])
    return np.column_stack([x.ravel(), np.tile(z, 2), np.tile(g, 2)])


def _mode_of(params: Parameters, poses: np.ndarray, theta: np.ndarray) -> tuple[tuple[WorkingMode, ...], np.ndarray]:
    """The working mode of each assembly, and whether a leg is singular there, shape (K,).

    theta_i = phi_i - kappa_i (RIGHT) puts the distal link counter-clockwise of
    the proximal one in the leg's plane, sin(alpha_i - theta_i) > 0; the 2D
    cross product e_theta x (P_i - C_i) = l_i2 sin(alpha_i - theta_i) reads it off.
    """
    knee_u, knee_w = _knees(params, theta)
    _, l2 = _leg_lengths(params)
    u, w = leg_targets(params, poses)
    sin_knee = (np.cos(theta) * (w - knee_w) - np.sin(theta) * (u - knee_u)) / l2
    modes = tuple(WorkingMode(*(Knee.RIGHT if value > 0 else Knee.LEFT for value in row)) for row in sin_knee)
    return modes, np.any(np.abs(sin_knee) < LEG_SINGULARITY_TOLERANCE, axis=1)


def _theta_text(theta: np.ndarray) -> str:
    return "theta = ({:.6g}, {:.6g}, {:.6g}) rad".format(*theta)


def assembly_modes(params: Parameters, theta, max_iter: int = 30) -> AssemblyModes:
    """Direct kinematics in closed form: every platform pose the actuator angles ``theta`` give.

    Args:
        params: the mechanism's parameters.
        theta: the actuator angles (theta_1, theta_2, theta_3), shape (3,) [rad].
        max_iter: Newton iterations allowed to polish each bracket.

    Returns:
        The assemblies, each with its working mode; none when theta does not
        assemble at all. Two assemblies within about one grid step in gamma of
        each other, which happens only next to a singular configuration (a
        tangency of the legs' circles), may be found as one.

    Raises:
        ParameterError: theta is not 3 finite angles.
    """
    theta = np.asarray(theta, dtype=float)
    if theta.shape != (3,) or not np.all(np.isfinite(theta)):
        raise ParameterError(f"theta must be 3 finite angles [rad], got {theta!r}")
    knee_u, knee_w = _knees(params, theta)
    pose = _assembly_seeds(params, knee_u, knee_w)
    iterations = np.zeros(len(pose), dtype=int)
    _, l2 = _leg_lengths(params)
    for _ in range(max_iter):
        F, step = _newton_step(params, pose, knee_u, knee_w)
        size = np.abs(F).max(axis=1)
        # Polish to rounding (Newton converges quadratically), and drop a seed
        # that diverges (its circle residual exceeds the legs' reach) or meets
        # a singular Jacobian (a non-finite step; NaN compares False).
        active = (size > FK_ROUNDING) & (size < l2.max()) & np.all(np.isfinite(step), axis=1)
        if not np.any(active):
            break
        pose[active] -= step[active]
        iterations[active] += 1
    F, _ = _newton_step(params, pose, knee_u, knee_w)
    good = np.all(np.isfinite(F), axis=1) & (np.abs(F).max(axis=1) < FK_TOLERANCE)
    pose, iterations = pose[good], iterations[good]
    pose[:, 2] = _wrapped(pose[:, 2])
    # Several seeds polish to one assembly: keep the first of each cluster.
    offset = np.abs(pose[:, None, :] - pose[None, :, :])
    offset[..., 2] = params.b4 * np.abs(_wrapped(pose[:, None, 2] - pose[None, :, 2]))
    repeat = np.any(np.tril(offset.max(axis=2) < FK_DUPLICATE_TOLERANCE, k=-1), axis=1)
    poses = pose[~repeat]
    return AssemblyModes(theta, poses, *_mode_of(params, poses, theta), iterations[~repeat])


@dataclasses.dataclass(frozen=True)
class ForwardKinematics:
    """Forward kinematics of one actuator configuration.

    Attributes:
        pose: (x_p, z_p, gamma) [m, m, rad], gamma in (-pi, pi].
        q: the tree configuration on the closures, its hips exactly at theta.
        residual: the closure residual norm of q, from Pinocchio [m, rad].
        iterations: Newton iterations that polished the pose.
        mode: the working mode of the assembly, the one asked for.
    """

    pose: np.ndarray
    q: np.ndarray
    residual: float
    iterations: int
    mode: WorkingMode


def platform_pose(mech: RrcRrsMechanism, q: np.ndarray) -> np.ndarray:
    """Read (x_p, z_p, gamma) off the platform frame of a tree configuration."""
    data = mech.create_data()
    pin.framesForwardKinematics(mech.model, data, q)
    oMp = data.oMf[mech.frame_id("platform")]
    R = oMp.rotation
    return np.array([oMp.translation[0], oMp.translation[2], np.arctan2(R[2, 1], R[1, 1])])


def _wrapped(angle: np.ndarray) -> np.ndarray:
    """Angles in (-pi, pi]."""
    return np.angle(np.exp(1j * np.asarray(angle)))


def forward_kinematics(
    mech: RrcRrsMechanism,
    theta,
    mode: WorkingMode = PAPER_MODE,
    guess=None,
    tol: float = 1e-13,
    max_iter: int = 50,
) -> ForwardKinematics:
    """Actuator angles theta -> the platform pose and q in working mode ``mode``.

    All the assemblies come from :func:`assembly_modes`; of those in ``mode``
    the one nearest ``guess`` (default: the trajectory's centre pose) is
    returned, distance measured in x_p, z_p and b4 gamma. Its q is the
    closed-form IK of the pose in ``mode`` with the hips set to ``theta``
    itself, checked against Pinocchio's closure residual.

    Args:
        mech: the 2-RRC/1-RRS mechanism (it needs ``mech.params``).
        theta: actuator angles, shape (3,) [rad], any winding.
        mode: the working mode the result must be in (or its name, e.g. "RRR").
        guess: a pose (x_p, z_p, gamma) near the wanted assembly.
        tol: largest closure residual accepted [m, rad].
        max_iter: Newton iterations allowed per assembly.

    Raises:
        ParameterError: theta is not 3 finite angles, guess not one finite
            pose, mode not a mode, or ``mech`` has no 2-RRC/1-RRS parameters.
        ClosureError: theta assembles in no mode at all (out of the workspace).
        WorkingModeError: theta assembles, but not in ``mode``; the message
            names the modes it does assemble in.
        SingularConfigurationError: the assembly puts a leg at a singularity.
    """
    if getattr(mech, "params", None) is None:
        raise ParameterError(
            "forward_kinematics needs a 2-RRC/1-RRS mechanism with parameters; "
            "assemble another mechanism with rrc_rrs_pin.closedloop.assemble"
        )
    mode = WorkingMode.of(mode)
    if guess is None:
        target = CENTRE_POSE
    else:
        target, single = _as_samples(guess)
        if not single:
            raise ParameterError(f"guess must be one pose (x_p, z_p, gamma), got shape {np.shape(guess)}")
        target = target[0]
    found = assembly_modes(mech.params, theta, max_iter)
    theta = found.theta
    if len(found.poses) == 0:
        raise ClosureError(
            f"{_theta_text(theta)} assembles in no working mode: no platform pose closes the three legs",
            residual=float("inf"), tolerance=tol,
        )
    candidates = found.in_mode(mode)
    if len(candidates) == 0:
        reached = ", ".join(found.regular_modes) or "no mode"
        count = int(found.singular.sum())
        singular = f"; {count} more put a leg at a singularity" if count else ""
        raise WorkingModeError(
            f"{_theta_text(theta)} has no assembly in working mode {mode.name}; it assembles in {reached}{singular}",
            theta=theta, mode=mode.name, reached=found.regular_modes,
        )
    offset = found.poses[candidates] - target
    offset[:, 2] = mech.params.b4 * _wrapped(offset[:, 2])
    best = candidates[int(np.argmin(np.linalg.norm(offset, axis=1)))]
    pose = found.poses[best]
    ik = inverse_kinematics(mech, pose, mode)
    # The closed form's branch check: IK of the found pose in ``mode`` gives theta back.
    if np.abs(_wrapped(ik.theta - theta)).max() > FK_BRANCH_TOLERANCE:
        raise SingularConfigurationError(
            f"{_theta_text(theta)}: the assembly {_pose_text(pose)} is on a leg singularity, between working modes"
        )
    q = ik.q.copy()
    q[mech.actuated_q] = theta
    residual = float(np.linalg.norm(closure_residual(mech, mech.create_data(), q)))
    if residual > tol:
        raise ClosureError(
            f"{_theta_text(theta)}: closure residual {residual:.3g} > {tol:.3g} at {_pose_text(pose)}; "
            "the mechanism's URDF does not match its parameters",
            residual=residual, tolerance=tol,
        )
    return ForwardKinematics(pose, q, residual, int(found.iterations[best]), mode)
