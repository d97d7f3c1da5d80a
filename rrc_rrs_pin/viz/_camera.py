"""Camera maths of the meshcat page: pure numpy, testable without a browser.

meshcat 0.3.2's page keeps its orbit controls aimed at the world origin, so
the viewer leaves the camera rig there and moves the image instead: a lens
shift (three.js's camera ``view`` offsets) brings the target to the image
centre. This module computes the default eye position that frames a model,
that lens shift, and the change from the Z-up world to the page's Y-up
three.js scene.
"""

from __future__ import annotations

import numpy as np

WORLD_TO_THREE = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
"""meshcat's three.js scene is Y-up: p_three = WORLD_TO_THREE @ p_world."""

DEFAULT_VIEW_DIRECTION = np.array([0.55, -1.0, 0.45])
"""From the target to the default eye: from the front (-y), a little to the right and above. The
mechanism's motion plane is x-z, so this shows it nearly face-on while the legs' depth stays readable."""

CAMERA_FOV_DEG = 75.0
"""Vertical field of view of meshcat 0.3.2's default perspective camera [deg]."""

DESIGN_ASPECT = 16.0 / 10.0
"""Page width / height assumed by the lens shift and the fit (a landscape browser window)."""

CAMERA_FILL = 0.8
"""The default view fills at most this fraction of the page's half-width and half-height."""

MIN_VIEW_RADIUS = 0.05
"""Floor on the framed radius, for a model with tiny visuals [m]."""


def tangent_coords(points: np.ndarray, eye: np.ndarray) -> tuple[tuple[np.ndarray, np.ndarray], np.ndarray]:
    """Image-plane tangent coordinates of world points (n, 3) for a camera at ``eye`` aiming at the origin.

    Uses three.js's look-at basis with world +z up: z_c = eye/|eye|,
    x_c = z x z_c normalised, y_c = z_c x x_c; the camera looks along -z_c.

    Returns:
        ((x_c . v / depth, y_c . v / depth), depth) for v = p - eye, with depth = -z_c . v [m].
    """
    z_c = eye / np.linalg.norm(eye)
    x_c = np.cross([0.0, 0.0, 1.0], z_c)
    if np.linalg.norm(x_c) < 1e-9:  # looking straight down or up
        x_c = np.array([1.0, 0.0, 0.0])
    x_c /= np.linalg.norm(x_c)
    y_c = np.cross(z_c, x_c)
    v = points - eye
    depth = -(v @ z_c)
    with np.errstate(divide="ignore", invalid="ignore"):
        return ((v @ x_c) / depth, (v @ y_c) / depth), depth


def bounding_sphere(corners: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre [m] and radius [m] of the axis-aligned box around points (n, 3), radius >= MIN_VIEW_RADIUS."""
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    return 0.5 * (lo + hi), max(0.5 * float(np.linalg.norm(hi - lo)), MIN_VIEW_RADIUS)


def fitted_eye(target: np.ndarray, corners: np.ndarray, radius: float) -> np.ndarray:
    """Nearest camera position along DEFAULT_VIEW_DIRECTION from ``target`` that frames every corner.

    Framed means: with the lens shift centring the target, every corner lies
    within CAMERA_FILL of the half-width and half-height of a DESIGN_ASPECT page.
    """
    direction = DEFAULT_VIEW_DIRECTION / np.linalg.norm(DEFAULT_VIEW_DIRECTION)
    tan_v = np.tan(np.radians(CAMERA_FOV_DEG) / 2.0)
    tan_h = tan_v * DESIGN_ASPECT
    distance = 0.5 * radius
    for _ in range(200):
        eye = target + distance * direction
        (x, y), depth = tangent_coords(np.vstack([target, corners]), eye)
        if np.linalg.norm(eye) > 1e-3 and np.all(depth > 0.02):
            # The lens shift moves the target to the centre: measure from it.
            if np.all(np.abs(x[1:] - x[0]) <= CAMERA_FILL * tan_h) and np.all(np.abs(y[1:] - y[0]) <= CAMERA_FILL * tan_v):
                return eye
        distance *= 1.05
    return eye


def lens_shift(target: np.ndarray, eye: np.ndarray) -> dict:
    """The three.js camera ``view`` that shows ``target`` at the image centre for a camera at ``eye``.

    The vertical shift is exact; the horizontal one is exact on a
    DESIGN_ASPECT page (or for a target in the vertical plane through the
    camera and the z axis) and scales with aspect / DESIGN_ASPECT otherwise.

    Returns:
        The ``view`` property: offsets as fractions of the full image.

    Raises:
        ValueError: the target is behind a camera aiming at the origin.
    """
    (tx, ty), depth = tangent_coords(np.asarray(target, dtype=float)[None, :], np.asarray(eye, dtype=float))
    if not depth[0] > 0.0:
        raise ValueError("the target is behind the camera")
    tan_half = np.tan(np.radians(CAMERA_FOV_DEG) / 2.0)
    return {
        "enabled": True,
        "fullWidth": 1.0,
        "fullHeight": 1.0,
        "offsetX": float(tx[0] / (2.0 * tan_half * DESIGN_ASPECT)),
        "offsetY": float(-ty[0] / (2.0 * tan_half)),
        "width": 1.0,
        "height": 1.0,
    }
