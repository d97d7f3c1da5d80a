"""Singularity indicators against the closed-form kinematics and finite differences of the IK."""

import numpy as np
import pytest

from rrc_rrs_pin.rrc_rrs import kinematics, singularity
from rrc_rrs_pin.errors import ParameterError, SingularConfigurationError, SingularMotionError, UnreachablePoseError
from rrc_rrs_pin.rrc_rrs.parameters import Parameters
from rrc_rrs_pin.rrc_rrs.trajectory import CycloidTrajectory, sample_times
from rrc_rrs_pin.rrc_rrs.working_modes import WorkingMode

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


# --------------------------------------------------------------------------- along a motion

# The silent wrong answer: x_p from 0.2 to 0.3 m at z_p = 0.24 m crosses det Jx = 0 near x_p = 0.266 m.
CROSSING = CycloidTrajectory(x_start=0.2, x_travel=0.1, z_start=0.24, z_travel=0.0, gamma_travel=0.0)


def _closed_form_det(pose: np.ndarray) -> float:
    """det Jx / b4 from the closed-form IK angles, written out as in kinematics.py's comment."""
    theta, alpha = kinematics.solve_legs(PARAMS, pose)
    a1, a2, a3, g = alpha[0], alpha[1], alpha[2], pose[2]
    return -np.cos(a1) * (np.sin(a2) * np.sin(a3 - g) + np.sin(a3) * np.sin(a2 - g))


def _crossing_time(trajectory, lo: float, hi: float) -> float:
    """Bisect the time where the closed-form det changes sign in [lo, hi] [s]."""
    f = lambda t: _closed_form_det(trajectory.sample([t]).pose[0])  # noqa: E731
    assert f(lo) * f(hi) < 0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if f(lo) * f(mid) > 0 else (lo, mid)
    return lo


def _track(trajectory, n: int, chunk: int) -> singularity.MotionTracker:
    t = sample_times(trajectory.duration, n)
    pose = trajectory.sample(t).pose
    tracker = singularity.MotionTracker(PARAMS)
    for start in range(0, n, chunk):
        tracker.update(t[start : start + chunk], pose[start : start + chunk])
    return tracker


@pytest.mark.parametrize("n, chunk", [(2001, 2001), (2001, 1164), (20001, 500)])
def test_a_direct_singularity_between_samples_is_caught_and_bracketed(n, chunk):
    """A det Jx sign change between two samples raises, naming 'direct' and Jx and an interval of one dt
    that holds the crossing found by bisection on the closed form (chunk 1164 splits the crossing interval)."""
    with pytest.raises(SingularMotionError) as caught:
        _track(CROSSING, n, chunk)
    error = caught.value
    start, end = error.interval
    assert error.kind == "direct" and error.leg is None and "Jx" in str(error) and "\n" not in str(error)
    assert end - start == pytest.approx(20.0 / (n - 1))
    assert start <= _crossing_time(CROSSING, 10.0, 14.0) <= end
    assert f"{start:.6g}" in str(error) and f"{end:.6g}" in str(error)


def _touching_leg1(margin_at_touch: float) -> tuple[np.ndarray, np.ndarray]:
    """Poses whose leg-1 reach rises to l11 + l12 - margin_at_touch at t = 0.537 s and falls again.

    z_p and gamma are fixed; x_p follows the reach r(t) = 0.4 - margin - 0.05 (t - 0.537)^2.
    """
    t = np.linspace(0.0, 1.0, 11)  # no sample at the touch
    reach = PARAMS.l11 + PARAMS.l12 - margin_at_touch - 0.05 * (t - 0.537) ** 2
    z = 0.25
    x = PARAMS.b1 - PARAMS.b3 + np.sqrt(reach**2 - z**2)
    return t, np.column_stack([x, np.full_like(x, z), np.zeros_like(x)])


def test_a_leg_touching_its_stretched_limit_between_samples_is_caught():
    """Leg 1 reaching full stretch between samples, and back, raises an inverse singularity of leg 1."""
    t, pose = _touching_leg1(0.0)
    assert np.all(singularity.indicators(PARAMS, pose).reachable)  # every sample is fine on its own
    with pytest.raises(SingularMotionError) as caught:
        singularity.MotionTracker(PARAMS).update(t, pose)
    start, end = caught.value.interval
    assert caught.value.kind == "inverse" and caught.value.leg == 1 and "leg 1" in str(caught.value)
    assert start < 0.537 < end and end - start == pytest.approx(0.2)


def test_a_leg_passing_near_its_limit_is_not_flagged():
    """The same motion 2 mm short of full stretch passes, and its conditioning minimum is at the sample nearest the touch."""
    t, pose = _touching_leg1(2e-3)
    tracker = singularity.MotionTracker(PARAMS)
    tracker.update(t[:5], pose[:5])
    tracker.update(t[5:], pose[5:])
    assert tracker.conditioning_minimum.time == pytest.approx(0.5)


def test_an_unreachable_sample_is_reported_with_its_time():
    """A pose beyond reach raises UnreachablePoseError whose message gives the sample's time."""
    t, pose = _touching_leg1(-1e-3)  # 1 mm beyond full stretch around t = 0.537 s
    reach = PARAMS.l11 + PARAMS.l12 + 1e-3 - 0.05 * (t - 0.537) ** 2
    first = t[np.argmax(reach > PARAMS.l11 + PARAMS.l12)]
    with pytest.raises(UnreachablePoseError, match=f"at t = {first:.4g} s: leg 1 cannot reach") as caught:
        singularity.MotionTracker(PARAMS).update(t, pose)
    assert caught.value.leg == 1 and caught.value.time == first


def test_the_papers_motion_is_far_from_any_singularity():
    """The paper's example passes, with its conditioning minimum the least over its samples."""
    trajectory = CycloidTrajectory()
    tracker = _track(trajectory, 2001, 300)
    t = sample_times(trajectory.duration, 2001)
    index = singularity.indicators(PARAMS, trajectory.sample(t).pose).conditioning
    assert tracker.conditioning_minimum.value == index.min() > 0.3
    assert tracker.conditioning_minimum.time == t[np.argmin(index)]
