"""Batched rollouts: a batch is B single reduced runs, whatever differs between them."""

import numpy as np
import pytest

from rrc_rrs_pin.rrc_rrs import dynamics, kinematics, reduced
from rrc_rrs_pin.errors import ParameterError, SingularConfigurationError
from rrc_rrs_pin.rrc_rrs.grid_law import BatchedGridLaw, GridTorqueLaw
from rrc_rrs_pin.rrc_rrs.model import rrc_rrs_mechanism
from rrc_rrs_pin.rrc_rrs.rollout import rollout
from rrc_rrs_pin.rrc_rrs.trajectory import PeriodicScreening

BATCH_TOLERANCE = 1e-12
"""A batched run against the same run alone [rad]: the same formulas, numpy's and math's rounding apart."""

DT = 1e-3
DURATION = 0.4


@pytest.fixture(scope="module")
def workload(mech):
    """Four runs of the periodic screening that differ in start state and in gains."""
    trajectory = PeriodicScreening()
    rng = np.random.default_rng(7)
    x0, xd0 = reduced.reduced_state(mech, *kinematics.trajectory_state(mech, trajectory, 0.0))
    X0 = x0 + rng.normal(size=(4, 3)) * np.array([0.003, 0.003, 0.01])
    XD0 = xd0 + rng.normal(size=(4, 3)) * 0.01
    kp, kd = rng.uniform(100.0, 800.0, 4), rng.uniform(5.0, 40.0, 4)
    return trajectory, X0, XD0, kp, kd


def _single(mech, trajectory, x0, xd0, kp, kd, integrator, compiled=True):
    law = GridTorqueLaw.computed_torque(mech, trajectory, DT, kp=kp, kd=kd, duration=DURATION)
    return reduced.simulate_reduced(mech, x0, xd0, law, dt=DT, duration=DURATION, integrator=integrator, compiled=compiled)


@pytest.mark.parametrize("integrator, compiled", [("euler", True), ("rk4", True), ("euler", False)])
def test_batched_run_equals_single_runs(mech, workload, integrator, compiled):
    """Each of B runs with its own start and gains equals simulate_reduced of that run alone, to 1e-12 rad.

    The single runs use the compiled kernel (when numba is installed) or the pure-Python one.
    """
    trajectory, X0, XD0, kp, kd = workload
    law = BatchedGridLaw.computed_torque(mech, trajectory, DT, kp, kd, duration=DURATION)
    batch = rollout(mech, X0, XD0, law, dt=DT, duration=DURATION, integrator=integrator)
    assert batch.completed.all()
    for b in range(len(X0)):
        single = _single(mech, trajectory, X0[b], XD0[b], kp[b], kd[b], integrator, compiled)
        np.testing.assert_array_equal(batch.t, single.t)
        assert np.abs(batch.theta[b] - dynamics.actuator_angles(mech, single.q)).max() <= BATCH_TOLERANCE
        assert np.abs(batch.tau[b] - single.tau).max() <= 1e3 * BATCH_TOLERANCE  # N m: kp (<= 800) times the angles
    # The runs do differ from each other, so the equality is not that of one run copied B times.
    assert np.abs(batch.theta[0] - batch.theta[1]).max() > 1e-4


def test_pinocchio_route_batch_equals_its_single_runs(mech, workload):
    """The batch through rneaInParallel (bias and M H columns) equals single runs through crba and rnea."""
    trajectory, X0, XD0, kp, kd = workload
    law = BatchedGridLaw.computed_torque(mech, trajectory, DT, kp[:2], kd[:2], duration=0.1)
    batch = rollout(mech, X0[:2], XD0[:2], law, dt=DT, duration=0.1, route="pinocchio", threads=1)
    for b in range(2):
        glaw = GridTorqueLaw.computed_torque(mech, trajectory, DT, kp=kp[b], kd=kd[b], duration=0.1)
        single = reduced.simulate_reduced(mech, X0[b], XD0[b], glaw, dt=DT, duration=0.1, integrator="euler", route="pinocchio")
        assert np.abs(batch.theta[b] - dynamics.actuator_angles(mech, single.q)).max() <= BATCH_TOLERANCE


def test_batch_with_different_parameters_equals_runs_of_each_mechanism(mech, workload):
    """Runs on different payloads and link masses equal single runs on mechanisms built from those parameters."""
    trajectory, X0, XD0, kp, kd = workload
    params = [mech.params, mech.params.replace(m0=10.0, m22=0.5)]
    law = BatchedGridLaw.computed_torque(mech, trajectory, DT, kp[:2], kd[:2], duration=0.2)
    batch = rollout(mech, X0[:2], XD0[:2], law, dt=DT, duration=0.2, params=params)
    for b, p in enumerate(params):
        other = rrc_rrs_mechanism(p)
        glaw = GridTorqueLaw.computed_torque(mech, trajectory, DT, kp=kp[b], kd=kd[b], duration=0.2)
        single = reduced.simulate_reduced(other, X0[b], XD0[b], glaw, dt=DT, duration=0.2, integrator="euler", route="pinocchio")
        assert np.abs(batch.theta[b] - dynamics.actuator_angles(other, single.q)).max() <= 1e-11  # crba route vs closed form
    assert np.abs(batch.theta[0] - batch.theta[1]).max() > 1e-4


def test_per_run_torque_tables(mech, workload):
    """A batch whose runs have their own feed-forward tables equals single runs with those tables."""
    trajectory, X0, XD0, kp, kd = workload
    base = GridTorqueLaw.computed_torque(mech, trajectory, DT, kp=0.0, kd=0.0, duration=0.2)
    tau_ff, theta_d, theta_dot_d = base.tables
    scales = np.array([1.0, 1.1])
    law = BatchedGridLaw(mech, base.t0, base.step, scales[:, None, None] * tau_ff, theta_d, theta_dot_d, kp[:2], kd[:2])
    batch = rollout(mech, X0[:2], XD0[:2], law, dt=DT, duration=0.2)
    for b in range(2):
        glaw = GridTorqueLaw(mech, base.t0, base.step, scales[b] * tau_ff, theta_d, theta_dot_d, kp[b], kd[b])
        single = reduced.simulate_reduced(mech, X0[b], XD0[b], glaw, dt=DT, duration=0.2, integrator="euler")
        assert np.abs(batch.theta[b] - dynamics.actuator_angles(mech, single.q)).max() <= BATCH_TOLERANCE


def test_a_failing_run_stops_alone(mech, workload):
    """A run with zero gains and no feed-forward falls out of the workspace; it is flagged, the other completes."""
    trajectory, X0, XD0, kp, kd = workload
    base = GridTorqueLaw.computed_torque(mech, trajectory, DT, kp=0.0, kd=0.0, duration=1.0)
    tau_ff, theta_d, theta_dot_d = base.tables
    law = BatchedGridLaw(mech, base.t0, base.step, np.stack([tau_ff, 0 * tau_ff]), theta_d, theta_dot_d,
                         np.array([kp[0], 0.0]), np.array([kd[0], 0.0]))
    batch = rollout(mech, X0[:2], XD0[:2], law, dt=DT, duration=1.0)
    assert batch.completed.tolist() == [True, False]
    assert 0 < batch.failed_at[1] < 1.0
    after = batch.t >= batch.failed_at[1]
    assert np.all(np.isnan(batch.theta[1, after])) and np.all(np.isfinite(batch.theta[1, ~after]))
    single = _single(mech, trajectory, X0[0], XD0[0], kp[0], kd[0], "euler")
    assert np.abs(batch.theta[0, : len(single.t)] - dynamics.actuator_angles(mech, single.q)).max() <= BATCH_TOLERANCE


def test_bad_batches_are_rejected(mech, workload):
    """Mismatched shapes, batch sizes and per-run parameters on the Pinocchio route raise ParameterError."""
    trajectory, X0, XD0, kp, kd = workload
    law = BatchedGridLaw.computed_torque(mech, trajectory, DT, kp, kd, duration=0.01)
    with pytest.raises(ParameterError, match=r"shape \(B, 3\)"):
        rollout(mech, X0[:, :2], XD0, law, dt=DT, duration=0.01)
    with pytest.raises(ParameterError, match="the law holds 4 runs"):
        rollout(mech, X0[:2], XD0[:2], law, dt=DT, duration=0.01)
    with pytest.raises(ParameterError, match="route='closed_form'"):
        rollout(mech, X0, XD0, law, dt=DT, duration=0.01, route="pinocchio", params=[mech.params] * 4)
    with pytest.raises(ParameterError, match="batch sizes"):
        BatchedGridLaw.computed_torque(mech, trajectory, DT, kp, kd[:3], duration=0.01)


def test_a_batch_with_a_start_at_a_direct_singularity_is_refused(mech):
    """One start where det Jx = 0 (leg 1's distal link vertical) refuses the whole batch before any step."""
    from .test_reduced import _leg1_upright

    law = BatchedGridLaw(mech, 0.0, 0.01, np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 3)), 0.0, 0.0)
    with pytest.raises(SingularConfigurationError, match="the start is refused: direct-kinematics singularity"):
        rollout(mech, np.stack([kinematics.CENTRE_POSE, _leg1_upright(mech)]), np.zeros((2, 3)), law, dt=DT, duration=0.01)


def test_too_big_a_batch_is_refused_before_allocating(mech):
    """B x steps past the work limit names the product, the limit and the keyword to raise it."""
    law = BatchedGridLaw(mech, 0.0, 0.01, np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 3)), 0.0, 0.0)
    X0 = np.tile(kinematics.CENTRE_POSE, (1000, 1))
    with pytest.raises(ParameterError, match=r"= 10001 x 1000 x 15 = 1\.5e\+08 values exceed the work limit of 5e\+07; .*max_values="):
        rollout(mech, X0, np.zeros_like(X0), law, dt=DT, duration=10.0)
