"""Trajectories: the paper's cycloid (Eq. 30) and the periodic screening motion."""

import math

import numpy as np
import pytest

from rrc_rrs_pin.errors import ParameterError
from rrc_rrs_pin.trajectory import CycloidTrajectory, PeriodicScreening, trajectory_from_mapping

FD_STEP = 1e-5  # [s]
FD_TOLERANCE = 1e-6  # relative; central differences O(h^2) on smooth sinusoids


def test_cycloid_spans_the_papers_stated_ranges():
    """Eq. 30 spans x_p in [-50, 50] mm, z_p in [180, 300] mm, gamma in [-pi/18, pi/18] (paper, section 4)."""
    s = CycloidTrajectory().sample(np.linspace(0, 20, 2001))
    assert s.pose[0] == pytest.approx([0.05, 0.18, -math.pi / 18])
    assert s.pose[-1] == pytest.approx([-0.05, 0.30, math.pi / 18])
    assert np.all(np.diff(s.pose[:, 1]) >= 0)
    assert abs(math.pi / 18 - 0.17) < 0.005  # the paper rounds to 0.17 rad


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
