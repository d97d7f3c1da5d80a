"""Singularity indicators against the closed-form kinematics and finite differences of the IK."""

import numpy as np
import pytest

from rrc_rrs_pin import kinematics, singularity
from rrc_rrs_pin.errors import ParameterError, SingularConfigurationError, UnreachablePoseError
from rrc_rrs_pin.parameters import Parameters
from rrc_rrs_pin.working_modes import WorkingMode

PARAMS = Parameters()


def _random_poses(seed: int, n: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-0.35, 0.35, n), rng.uniform(-0.1, 0.45, n), rng.uniform(-1.2, 1.2, n)])


@pytest.mark.parametrize("mode", WorkingMode.all(), ids=str)
def test_reachability_agrees_with_the_inverse_kinematics(mode):
    poses = _random_poses(1, 400)
    ind = singularity.indicators(PARAMS, poses, mode)
    assert 20 < ind.reachable.sum() < 380  # the sample straddles the workspace boundary
    for pose, reachable in zip(poses, ind.reachable):
        if reachable:
            kinematics.solve_legs(PARAMS, pose, mode)
        else:
            with pytest.raises(UnreachablePoseError):
                kinematics.solve_legs(PARAMS, pose, mode)


@pytest.mark.parametrize("mode", WorkingMode.all(), ids=str)
def test_knee_sine_and_determinant_match_the_closed_form(mode):
    poses = _random_poses(2, 300)
    ind = singularity.indicators(PARAMS, poses, mode)
    poses = poses[ind.reachable]
    theta, alpha = kinematics.solve_legs(PARAMS, poses, mode)
    np.testing.assert_allclose(ind.knee_sine[ind.reachable], np.sin(alpha - theta), atol=1e-12)
    a1, a2, a3, g = alpha[:, 0], alpha[:, 1], alpha[:, 2], poses[:, 2]
    # det Jx / b4 written out independently (kinematics.py's comment).
    det = -np.cos(a1) * (np.sin(a2) * np.sin(a3 - g) + np.sin(a3) * np.sin(a2 - g))
    np.testing.assert_allclose(ind.direct_det[ind.reachable], det, atol=1e-12)


@pytest.mark.parametrize("mode", [WorkingMode.from_name("RRR"), WorkingMode.from_name("LRL")], ids=str)
def test_conditioning_is_the_inverse_condition_number_of_a_finite_difference_jacobian(mode):
    poses = _random_poses(3, 200)
    ind = singularity.indicators(PARAMS, poses, mode)
    h, b4 = 1e-6, PARAMS.b4
    checked = 0
    for pose, index, margin in zip(poses, ind.conditioning, ind.reach_margin):
        if not np.isfinite(index) or margin.min() < 1e-3 or index < 1e-3:
            continue
        J = np.empty((3, 3))
        for j in range(3):
            step = np.zeros(3)
            step[j] = h if j < 2 else h / b4  # gamma as an arc of radius b4
            plus, _ = kinematics.solve_legs(PARAMS, pose + step, mode)
            minus, _ = kinematics.solve_legs(PARAMS, pose - step, mode)
            J[:, j] = (plus - minus) / (2 * h)
        s = np.linalg.svd(J, compute_uv=False)
        assert index == pytest.approx(s[-1] / s[0], rel=1e-6)
        checked += 1
    assert checked > 30


def test_a_stretched_leg_has_a_zero_knee_sine_and_conditioning():
    # Leg 1 straight along +X from B1 at the pose's height 0: r = l11 + l12.
    pose = np.array([PARAMS.b1 - PARAMS.b3 + PARAMS.l11 + PARAMS.l12, 0.0, 0.0])
    with pytest.raises((SingularConfigurationError, UnreachablePoseError)):
        kinematics.solve_legs(PARAMS, pose)
    ind = singularity.indicators(PARAMS, pose)
    assert ind.reach_margin[0, 0] == pytest.approx(0.0, abs=1e-15)
    assert ind.stretched[0, 0]
    assert abs(ind.knee_sine[0, 0]) < 1e-7
    assert ind.conditioning[0] < 1e-6


def test_bad_input_is_one_clear_error():
    with pytest.raises(ParameterError, match="shape"):
        singularity.indicators(PARAMS, [0.0, 0.2])
    with pytest.raises(ParameterError, match="NaN"):
        singularity.indicators(PARAMS, [0.0, np.nan, 0.0])
