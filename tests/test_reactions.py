"""Batched closure reactions against the per-sample Pinocchio Jacobian and least-squares route."""

import numpy as np
import pinocchio as pin
import pytest

from rrc_rrs_pin import closedloop
from rrc_rrs_pin.rrc_rrs import dynamics, kinematics, reactions
from rrc_rrs_pin.errors import ParameterError
from rrc_rrs_pin.rrc_rrs.trajectory import PeriodicScreening, PoseSamples, sample_times
from rrc_rrs_pin.rrc_rrs.working_modes import WorkingMode

from .conftest import random_poses

JACOBIAN_TOLERANCE = 1e-12
"""Closed-form J_c against Pinocchio's [m, 1]: both are sums of a few products of O(0.1 m) lengths."""

REACTION_TOLERANCE = 1e-12
"""Relative agreement of the 7x7 solve with the min-norm lstsq reactions (both exact on a consistent system)."""


def _random_motion(mech, rng, mode, n=6):
    poses = random_poses(rng, n)
    return kinematics.tree_motion(mech, poses, rng.normal(size=(n, 3)) * 0.3, rng.normal(size=(n, 3)) * 3.0, mode)


@pytest.mark.parametrize("mode", WorkingMode.all(), ids=str)
def test_closed_form_closure_jacobian_equals_pinocchio(mech, rng, mode):
    """The closed-form J_c equals closedloop.closure_jacobian (frame Jacobians of Pinocchio) at random poses."""
    motion = _random_motion(mech, rng, mode)
    J = reactions.closed_form_closure_jacobian(mech, motion)
    data = mech.create_data()
    for k, q in enumerate(motion.q):
        assert np.abs(J[k] - closedloop.closure_jacobian(mech, data, q)).max() <= JACOBIAN_TOLERANCE


@pytest.mark.parametrize("mode", [WorkingMode.from_name("RRR"), WorkingMode.from_name("LRL")], ids=str)
def test_reactions_equal_the_min_norm_least_squares_reactions(mech, rng, mode):
    """closure_reactions equals lstsq(J_c^T, rnea - S^T tau) sample by sample, at fast random states."""
    motion = _random_motion(mech, rng, mode, n=8)
    data = mech.create_data()
    generalized = np.array([pin.rnea(mech.model, data, q, v, a) for q, v, a in zip(motion.q, motion.v, motion.a)])
    tau = np.einsum("nvj,nv->nj", motion.G, generalized)
    lam = reactions.closure_reactions(mech, motion, generalized, tau)
    for k in range(len(lam)):
        residual = generalized[k].copy()
        residual[mech.actuated_v] -= tau[k]
        J = closedloop.closure_jacobian(mech, data, motion.q[k])
        expected = np.linalg.lstsq(J.T, residual, rcond=None)[0]
        assert np.abs(lam[k] - expected).max() <= REACTION_TOLERANCE * max(1.0, np.abs(expected).max())
        # and the reactions balance the tree's equations, actuated rows included
        assert np.abs(J.T @ lam[k] - residual).max() <= REACTION_TOLERANCE * np.abs(residual).max()


def test_driving_torques_reactions_along_the_screening_equal_per_sample_least_squares(mech):
    """Along the periodic screening, driving_torques(reactions=True) equals the per-sample min-norm lstsq."""
    samples = PeriodicScreening().sample(sample_times(2.0, 101))
    inverse = dynamics.driving_torques(mech, samples, reactions=True)
    data = mech.create_data()
    motion = inverse.motion
    for k in range(0, len(samples), 10):
        residual = pin.rnea(mech.model, data, motion.q[k], motion.v[k], motion.a[k]).copy()
        residual[mech.actuated_v] -= inverse.tau[k]
        J = closedloop.closure_jacobian(mech, data, motion.q[k])
        expected = np.linalg.lstsq(J.T, residual, rcond=None)[0]
        assert np.abs(inverse.reactions[k] - expected).max() <= REACTION_TOLERANCE * np.abs(expected).max()


def test_dropped_rows_are_the_welds_moments_about_y_and_z(mech, rng):
    """The two rows left out are the weld's moment rows about Y and Z, exactly zero in Pinocchio's J_c at random poses."""
    kept = reactions._kept_rows(mech)
    weld_start = mech.closures[0].rows
    assert sorted(set(range(mech.constraint_rows)) - set(kept)) == [weld_start + 4, weld_start + 5]
    assert len(kept) == len(mech.passive_v)
    data = mech.create_data()
    nonzero = np.zeros(mech.constraint_rows, dtype=bool)
    for mode in WorkingMode.all():
        for pose in random_poses(rng, 3):
            J = closedloop.closure_jacobian(mech, data, kinematics.inverse_kinematics(mech, pose, mode).q)
            nonzero |= np.abs(J).max(axis=1) > 0.0
    assert np.array_equal(np.flatnonzero(nonzero), kept)


def test_mismatched_shapes_are_rejected(mech):
    """generalized and tau must match the motion's samples."""
    samples = PoseSamples(np.zeros(1), kinematics.CENTRE_POSE[None], np.zeros((1, 3)), np.zeros((1, 3)))
    motion = kinematics.tree_motion(mech, samples.pose, samples.pose_dot, samples.pose_ddot)
    with pytest.raises(ParameterError, match="generalized must be"):
        reactions.closure_reactions(mech, motion, np.zeros((2, mech.model.nv)), np.zeros((1, 3)))
