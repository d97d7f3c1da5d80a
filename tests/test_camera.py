"""The viewer's camera maths (rrc_rrs_pin.viz._camera), checked without a browser.

The reference is an independent pinhole camera: a look-at rotation built
from its definition (optical axis through the origin, world z up) and a
perspective projection with three.js's view offset, written out here.
"""

import numpy as np
import pytest

from rrc_rrs_pin.viz import _camera

RNG_SEED = 20251213


def pinhole_ndc(points: np.ndarray, eye: np.ndarray, view: dict | None = None) -> np.ndarray:
    """Normalised device coordinates (n, 2) of world points for a camera at ``eye`` looking at the origin.

    three.js's PerspectiveCamera: ndc = (x / (-z tan_h), y / (-z tan_v)) in camera axes, and a view
    offset (ox, oy) as fractions of the full image shifts them by (-2 ox, +2 oy).
    """
    forward = -eye / np.linalg.norm(eye)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    v = points - eye
    depth = v @ forward
    tan_v = np.tan(np.radians(_camera.CAMERA_FOV_DEG) / 2)
    ndc = np.column_stack([(v @ right) / (depth * tan_v * _camera.DESIGN_ASPECT), (v @ up) / (depth * tan_v)])
    if view is not None:
        ndc += [-2.0 * view["offsetX"], 2.0 * view["offsetY"]]
    return ndc


def test_tangent_coordinates_match_a_pinhole_camera():
    """tangent_coords / tan(half field of view) equals the pinhole's normalised coordinates."""
    rng = np.random.default_rng(RNG_SEED)
    eye = np.array([0.6, -1.1, 0.5])
    points = rng.uniform(-0.3, 0.3, (20, 3))
    (x, y), depth = _camera.tangent_coords(points, eye)
    tan_v = np.tan(np.radians(_camera.CAMERA_FOV_DEG) / 2)
    np.testing.assert_allclose(np.column_stack([x / (tan_v * _camera.DESIGN_ASPECT), y / tan_v]), pinhole_ndc(points, eye), atol=1e-12)
    assert np.all(depth > 0)


@pytest.mark.parametrize("target", [[0.0, 0.0, 0.25], [0.1, -0.05, 0.3], [-0.2, 0.1, 0.05]])
def test_lens_shift_puts_the_target_at_the_image_centre(target):
    """With the lens shift, the target projects to the image centre (exactly on a 16:10 page)."""
    target = np.array(target)
    eye = target + 0.9 * _camera.DEFAULT_VIEW_DIRECTION
    view = _camera.lens_shift(target, eye)
    assert np.abs(pinhole_ndc(target[None], eye, view)).max() < 1e-12
    assert np.abs(pinhole_ndc(target[None], eye)).max() > 1e-3  # not centred without it: the shift matters


def test_a_target_behind_the_camera_is_refused():
    """The lens shift cannot centre a point behind the camera."""
    with pytest.raises(ValueError, match="behind"):
        _camera.lens_shift(np.array([3.0, -6.0, 3.0]), np.array([1.0, -2.0, 1.0]))


def test_fitted_eye_frames_every_corner_and_is_nearly_the_nearest():
    """Every corner lands within CAMERA_FILL of the page; 10 % closer, one does not."""
    rng = np.random.default_rng(RNG_SEED)
    corners = rng.uniform([-0.3, -0.2, 0.0], [0.3, 0.2, 0.45], (16, 3))
    center, radius = _camera.bounding_sphere(corners)
    eye = _camera.fitted_eye(center, corners, radius)
    view = _camera.lens_shift(center, eye)
    assert np.abs(pinhole_ndc(corners, eye, view)).max() <= _camera.CAMERA_FILL + 1e-12
    closer = center + 0.9 * (eye - center)
    assert np.abs(pinhole_ndc(corners, closer, _camera.lens_shift(center, closer))).max() > _camera.CAMERA_FILL


def test_world_to_three_is_the_pages_y_up_rotation():
    """World +z (up) is three.js +y, world +y is three.js -z, and the map is a rotation."""
    R = _camera.WORLD_TO_THREE
    np.testing.assert_array_equal(R @ [0, 0, 1], [0, 1, 0])
    np.testing.assert_array_equal(R @ [0, 1, 0], [0, 0, -1])
    assert np.allclose(R @ R.T, np.eye(3)) and np.linalg.det(R) == pytest.approx(1.0)


def test_bounding_sphere_has_a_floor_radius():
    """A point-sized model still gets MIN_VIEW_RADIUS, so the camera never sits on it."""
    center, radius = _camera.bounding_sphere(np.zeros((8, 3)))
    assert radius == _camera.MIN_VIEW_RADIUS and np.array_equal(center, np.zeros(3))
