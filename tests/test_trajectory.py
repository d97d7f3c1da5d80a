"""Trajectories: the paper's cycloid (Eq. 30) and the periodic screening motion."""

import math

import numpy as np
import pytest

from rrc_rrs_pin.errors import ParameterError
from rrc_rrs_pin.rrc_rrs.trajectory import CycloidTrajectory, PeriodicScreening, sample_times, trajectory_from_mapping

FD_STEP = 1e-5  # [s]
FD_TOLERANCE = 1e-6  # relative; central differences O(h^2) on smooth sinusoids


def test_cycloid_spans_the_papers_stated_ranges():
    """Eq. 30 spans x_p in [-50, 50] mm, z_p in [180, 300] mm, gamma in [-pi/18, pi/18] (paper, section 4)."""
    s = CycloidTrajectory().sample(np.linspace(0, 20, 2001))
    assert s.pose[0] == pytest.approx([0.05, 0.18, -math.pi / 18])
    assert s.pose[-1] == pytest.approx([-0.05, 0.30, math.pi / 18])
    assert np.all(np.diff(s.pose[:, 1]) >= 0)


def test_cycloid_starts_and_stops_at_rest():
    """s(t) has zero rate and acceleration at both ends, so the motion is rest to rest."""
    s = CycloidTrajectory().sample([0.0, 20.0])
    assert np.abs(s.pose_dot).max() < 1e-15 and np.abs(s.pose_ddot).max() < 1e-15


@pytest.mark.parametrize("trajectory", [CycloidTrajectory(), PeriodicScreening(), PeriodicScreening(ramp=0.2, frequency=5.0)])
def test_derivatives_match_finite_differences(trajectory):
    """pose_dot and pose_ddot equal central differences of pose and pose_dot."""
    t = np.linspace(0.05, trajectory.duration - 0.05, 37)
    h = FD_STEP
    s, plus, minus = trajectory.sample(t), trajectory.sample(t + h), trajectory.sample(t - h)
    scale_v = max(1e-3, np.abs(s.pose_dot).max())
    scale_a = max(1e-3, np.abs(s.pose_ddot).max())
    assert np.abs(s.pose_dot - (plus.pose - minus.pose) / (2 * h)).max() < FD_TOLERANCE * scale_v
    assert np.abs(s.pose_ddot - (plus.pose_dot - minus.pose_dot) / (2 * h)).max() < FD_TOLERANCE * scale_a


def test_periodic_motion_starts_smoothly_at_the_centre():
    """At t = 0 the periodic motion is at its centre, at rest, with zero acceleration; after the ramp it is a pure sinusoid."""
    p = PeriodicScreening()
    s = p.sample([0.0])
    assert s.pose[0] == pytest.approx(p.centre) and np.abs(s.pose_dot).max() == 0 and np.abs(s.pose_ddot).max() == 0
    t = np.array([0.7, 1.3])
    late = p.sample(t)
    expected = np.array(p.centre) + np.array(p.amplitude) * np.sin(2 * np.pi * p.frequency * t[:, None] + np.array(p.phase))
    assert np.abs(late.pose - expected).max() < 1e-15


def test_trajectory_tables_parse_and_reject_bad_keys():
    """A [trajectory] table builds either kind; unknown keys and bad values are ParameterErrors."""
    assert trajectory_from_mapping({"kind": "periodic", "frequency": 4}).frequency == 4
    assert trajectory_from_mapping({"T1": 10}).T1 == 10
    with pytest.raises(ParameterError, match="unknown trajectory key 'frequncy'; did you mean 'frequency'"):
        trajectory_from_mapping({"kind": "periodic", "frequncy": 4})
    with pytest.raises(ParameterError, match="list of 3 numbers"):
        trajectory_from_mapping({"kind": "periodic", "centre": [0, 1]})
    with pytest.raises(ParameterError, match="'T1' must be > 0"):
        trajectory_from_mapping({"T1": 0})


@pytest.mark.parametrize(
    "make, words",
    [
        (lambda: CycloidTrajectory(T1=math.inf), ["'T1'", "finite", "inf"]),
        (lambda: CycloidTrajectory(x_start=math.nan), ["'x_start'", "finite", "nan"]),
        (lambda: CycloidTrajectory(T1=-20.0), ["'T1'", "> 0", "-20"]),
        (lambda: CycloidTrajectory(T1=10**400), ["'T1'", "too large"]),
        (lambda: CycloidTrajectory(T1="20"), ["'T1'", "number", "'20'"]),
        (lambda: PeriodicScreening(frequency=math.inf), ["'frequency'", "finite"]),
        (lambda: PeriodicScreening(duration=0.0), ["'duration'", "> 0"]),
        (lambda: PeriodicScreening(centre=(0.0, 0.24)), ["'centre'", "3 numbers"]),
        (lambda: PeriodicScreening(amplitude=(0.01, math.nan, 0.05)), ["'amplitude'[1]", "finite"]),
        (lambda: sample_times(-20.0, 10), ["duration", "> 0", "-20"]),
        (lambda: sample_times(20.0, 1), ["samples", ">= 2"]),
        (lambda: sample_times(20.0, 10.0), ["samples", "integer"]),
    ],
)
def test_the_api_refuses_what_the_cli_refuses(make, words):
    """Constructors and sample_times check finiteness, positivity and types, with one line naming the value."""
    with pytest.raises(ParameterError) as caught:
        make()
    assert "\n" not in str(caught.value)
    for word in words:
        assert word in str(caught.value)


def test_numpy_scalars_are_numbers():
    """np.float32 and np.int64 are accepted like floats and ints, and stored as plain floats."""
    trajectory = CycloidTrajectory(T1=np.float32(8), x_start=np.float64(0.04))
    assert trajectory.T1 == 8.0 and type(trajectory.T1) is float and trajectory.x_start == 0.04
    periodic = PeriodicScreening(centre=np.array([0.0, 0.24, 0.0]), frequency=np.int64(4))
    assert periodic.centre == (0.0, 0.24, 0.0) and periodic.frequency == 4.0
    assert np.array_equal(sample_times(np.float32(2), np.int64(5)), np.linspace(0.0, 2.0, 5))


def test_chunks_of_the_time_grid_are_the_grid():
    """sample_times in chunks gives exactly np.linspace's values, the last one the duration."""
    whole = np.linspace(0.0, 20.0, 2001)
    chunks = np.concatenate([sample_times(20.0, 2001, k, min(2001, k + 333)) for k in range(0, 2001, 333)])
    assert np.array_equal(chunks, whole) and chunks[-1] == 20.0
