"""Shared fixtures: the mechanism of the paper's example and seeded samples."""

import logging

import numpy as np
import pytest

from rrc_rrs_pin.rrc_rrs.model import load_mechanism
from rrc_rrs_pin.rrc_rrs.trajectory import CycloidTrajectory, sample_times


@pytest.fixture(scope="session")
def mech():
    """The 2-RRC/1-RRS mechanism of the paper's example, from the committed URDF."""
    logging.getLogger("rrc_rrs_pin.rrc_rrs.model").setLevel(logging.ERROR)  # the known inertia warning
    return load_mechanism()


@pytest.fixture(scope="session")
def paper_samples():
    """The paper's trajectory (Eq. 30) at 201 instants over its 20 s."""
    trajectory = CycloidTrajectory()
    return trajectory.sample(sample_times(trajectory.duration, 201))


def random_poses(rng: np.random.Generator, n: int) -> np.ndarray:
    """Seeded poses in a box around the paper's workspace, all reachable in every mode."""
    low, high = np.array([-0.06, 0.17, -0.2]), np.array([0.06, 0.31, 0.2])
    return low + (high - low) * rng.random((n, 3))


@pytest.fixture
def rng():
    return np.random.default_rng(20251211)
