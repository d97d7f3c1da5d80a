"""Partial closures: a hinge, a cylinder, a planar joint or a distance rod at a cut.

Pinocchio's constraint models keep 3 rows (a point) or 6 (a weld), never the
5 of a hinge. Here such a closure still has its ``RigidConstraintModel``
(6D, or 3D for a distance), but only for the placements oMc1, oMc2 that
``cm.calc`` gives; its rows are scalar functions of them. With positions
p1, p2, rotations R1, R2 (world), d = p1 - p2, the closure's unit axis ``a``
in frame1's axes (and in frame2's: the two frames agree about it), u and
w = a x u completing it to a right-handed basis, and b_x = R1 x, f = R2 a:

    hinge     r = [d ; b_u . f ; b_w . f]                  5 rows [m, -]
    cylinder  r = [b_u . d ; b_w . d ; b_u . f ; b_w . f]  4 rows
    planar    r = [b_a . d ; b_u . f ; b_w . f]            3 rows (a is the normal)
    distance  r = |d| - L                                  1 row  [m]

b_u . f and b_w . f are the components of frame2's axis across frame1's:
the sines of its tilt. Every row is a product of world vectors that turn
with a frame (x' = w_i x x, x'' = alpha_i x x + w_i x (w_i x x) at a = 0) or
of d (d' = v1 - v2, d'' = the difference of the points' classical
accelerations), so the Jacobian rows are r's exact derivative and the
drift its exact second derivative at a = 0, everywhere, not only on the
closures. The reaction lam conjugate to a row is the generalised force
along it: the rod's tension [N] for a distance, forces [N] and the moments
that hold the tilt [N m] otherwise.
"""

from __future__ import annotations

import functools

import numpy as np
import pinocchio as pin

from ._errors import SingularConfigurationError
from ._spec import Closure

COINCIDENT_POINTS = 1e-12
"""Distance between a distance closure's points below which the rod has no direction [m]."""


@functools.lru_cache(maxsize=None)
def axis_basis(axis: tuple[float, float, float]) -> np.ndarray:
    """(a, u, w), shape (3, 3): the unit axis and two unit vectors across it, a right-handed basis."""
    a = np.asarray(axis, dtype=float)
    helper = np.eye(3)[int(np.argmin(np.abs(a)))]  # the world axis least aligned with a
    u = _cross(a, helper)
    u /= np.linalg.norm(u)
    basis = np.array([a, u, _cross(a, u)])
    basis.flags.writeable = False
    return basis


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b of 3-vectors: pin.skew costs a tenth of np.cross on these sizes."""
    return pin.skew(a) @ b


def _tilt_vectors(closure: Closure, R1: np.ndarray, R2: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """World vectors b_a, b_u, b_w (frame1's basis) and f (frame2's axis)."""
    a, u, w = axis_basis(closure.axis)
    return R1 @ a, R1 @ u, R1 @ w, R2 @ a


def _across(closure: Closure, b_a: np.ndarray, b_u: np.ndarray, b_w: np.ndarray) -> list[np.ndarray]:
    """The frame1 vectors whose dot product with d are rows: none for a hinge (d itself is)."""
    return {"hinge": [], "cylinder": [b_u, b_w], "planar": [b_a]}[closure.kind]


def _direction(closure: Closure, d: np.ndarray) -> tuple[np.ndarray, float]:
    length = float(np.linalg.norm(d))
    if length < COINCIDENT_POINTS:
        raise SingularConfigurationError(
            f"distance closure '{closure.name}': its two points coincide ({length:.3g} m apart), so the rod has no direction"
        )
    return d / length, length


def residual(closure: Closure, oMc1: pin.SE3, oMc2: pin.SE3) -> np.ndarray:
    """The closure's residual rows (module docstring), shape (closure.rows,)."""
    d = oMc1.translation - oMc2.translation
    if closure.kind == "distance":
        return np.array([_direction(closure, d)[1] - closure.distance])
    b_a, b_u, b_w, f = _tilt_vectors(closure, oMc1.rotation, oMc2.rotation)
    position = [d] if closure.kind == "hinge" else [np.array([b @ d for b in _across(closure, b_a, b_u, b_w)])]
    return np.concatenate([*position, [b_u @ f, b_w @ f]])


def jacobian(closure: Closure, oMc1: pin.SE3, oMc2: pin.SE3, J1: np.ndarray, J2: np.ndarray) -> np.ndarray:
    """dr/dq, shape (closure.rows, nv), from the frames' LOCAL_WORLD_ALIGNED Jacobians J1, J2 (6, nv).

    (b . d)' = (b x d) . w1 + b . (v1 - v2) and (b . f)' = (b x f) . (w1 - w2).
    """
    d = oMc1.translation - oMc2.translation
    J_d = J1[:3] - J2[:3]
    if closure.kind == "distance":
        return _direction(closure, d)[0][None, :] @ J_d
    b_a, b_u, b_w, f = _tilt_vectors(closure, oMc1.rotation, oMc2.rotation)
    rows = [J_d] if closure.kind == "hinge" else [_cross(b, d) @ J1[3:] + b @ J_d for b in _across(closure, b_a, b_u, b_w)]
    J_w = J1[3:] - J2[3:]
    rows += [_cross(b_u, f) @ J_w, _cross(b_w, f) @ J_w]
    return np.vstack(rows)


def _rates(x: np.ndarray, w: np.ndarray, alpha: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(x', x'') of a world vector fixed in a body turning at w with angular acceleration alpha."""
    x_dot = _cross(w, x)
    return x_dot, _cross(alpha, x) + _cross(w, x_dot)


def drift(closure: Closure, oMc1: pin.SE3, oMc2: pin.SE3, motion1: tuple, motion2: tuple) -> np.ndarray:
    """Jdot v: r's second derivative at a = 0, shape (closure.rows,).

    Args:
        closure: the closure.
        oMc1, oMc2: its frames' placements.
        motion1, motion2: each frame's (point velocity, angular velocity,
            classical point acceleration, angular acceleration) at a = 0, world axes.
    """
    v1, w1, acc1, alpha1 = motion1
    v2, w2, acc2, alpha2 = motion2
    d = oMc1.translation - oMc2.translation
    d_dot, d_ddot = v1 - v2, acc1 - acc2
    if closure.kind == "distance":
        n, length = _direction(closure, d)
        along = float(n @ d_dot)
        return np.array([n @ d_ddot + (d_dot @ d_dot - along * along) / length])
    b_a, b_u, b_w, f = _tilt_vectors(closure, oMc1.rotation, oMc2.rotation)
    f_dot, f_ddot = _rates(f, w2, alpha2)
    parts = [d_ddot] if closure.kind == "hinge" else []
    for b in _across(closure, b_a, b_u, b_w):
        b_dot, b_ddot = _rates(b, w1, alpha1)
        parts.append([b_ddot @ d + 2.0 * b_dot @ d_dot + b @ d_ddot])
    for b in (b_u, b_w):
        b_dot, b_ddot = _rates(b, w1, alpha1)
        parts.append([b_ddot @ f + 2.0 * b_dot @ f_dot + b @ f_ddot])
    return np.concatenate(parts)
