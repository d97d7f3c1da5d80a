"""No hidden state: a Mechanism never changes, its scratch lives in the data it creates, and lcaba's damping is calibrated in a visible step.

Pinocchio's own split of Model (what does not change) and Data (scratch
space, one per thread) is the pattern: two datas of one mechanism compute
independently, a plain ``pin.Data`` gives the same answers, and no result
depends on what was computed before it.
"""

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from rrc_rrs_pin import closedloop
from rrc_rrs_pin.closedloop import MechanismData, ParameterError

from .models import mechanisms


@pytest.fixture(scope="module")
def five_bar(tmp_path_factory):
    spec = mechanisms.five_bar(40.0)
    mech = closedloop.load_mechanism(*spec.write(tmp_path_factory.mktemp("five_bar")), visuals=False)
    guess = pin.neutral(mech.model)
    guess[mech.joint_index_q("left_elbow")], guess[mech.joint_index_q("right_elbow")] = -1.3, 1.3
    q_a = closedloop.assemble(mech, [1.9, 1.2], guess).q
    q_b = closedloop.assemble(mech, [2.2, 1.0], q_a).q
    return mech, q_a, q_b


def test_a_mechanism_holds_no_scratch_and_its_data_is_a_pinocchio_data(five_bar):
    mech, _, _ = five_bar
    assert not any(f.name.startswith("_") for f in dataclasses.fields(mech))
    data = mech.create_data()
    assert isinstance(data, MechanismData) and isinstance(data, pin.Data) and data.mechanism is mech
    assert len(data.constraint_datas) == len(mech.closures)
    with pytest.raises(dataclasses.FrozenInstanceError):
        mech.closures = ()


def test_two_datas_compute_independently_and_a_plain_data_agrees(five_bar):
    """Interleaving two states on two datas gives what each gives alone, bit for bit; a plain pin.Data the same."""
    mech, q_a, q_b = five_bar
    alone_a = closedloop.closure_jacobian(mech, mech.create_data(), q_a)
    alone_b = closedloop.closure_jacobian(mech, mech.create_data(), q_b)
    data_a, data_b = mech.create_data(), mech.create_data()
    closedloop.closure_residual(mech, data_a, q_a)
    closedloop.closure_residual(mech, data_b, q_b)
    # data_a's closure placements must still be q_a's after data_b computed q_b:
    r_a = np.concatenate([cd.oMc1.translation - cd.oMc2.translation for cd in data_a.constraint_datas])
    assert np.abs(r_a).max() < 1e-12
    assert np.array_equal(closedloop.closure_jacobian(mech, data_a, q_a), alone_a)
    assert np.array_equal(closedloop.closure_jacobian(mech, data_b, q_b), alone_b)
    plain = mech.model.createData()
    assert np.array_equal(closedloop.closure_jacobian(mech, plain, q_b), alone_b)
    drift = closedloop.closure_drift(mech, mech.create_data(), q_b, np.ones(mech.model.nv))
    assert np.array_equal(closedloop.closure_drift(mech, plain, q_b, np.ones(mech.model.nv)), drift)


def test_forward_dynamics_does_not_depend_on_what_came_before(five_bar):
    """The answer at state B is the same, to the bit, whether or not a very different state A was solved first."""
    mech, q_a, q_b = five_bar
    data = mech.create_data()
    v_a = closedloop.consistent_velocity(mech, data, q_a, [30.0, -20.0])
    v_b = closedloop.consistent_velocity(mech, data, q_b, [0.1, 0.2])
    fresh = closedloop.forward_dynamics(mech, q_b, v_b, [1.0, -2.0])
    closedloop.forward_dynamics(mech, q_a, v_a, [500.0, 300.0])
    again = closedloop.forward_dynamics(mech, q_b, v_b, [1.0, -2.0])
    assert np.array_equal(fresh.a, again.a) and fresh.mu == again.mu


def test_lcaba_needs_a_visible_calibration(five_bar):
    mech, q_a, _ = five_bar
    solver = closedloop.DynamicsSolver(mech)
    assert not solver.calibrated
    v, tau = np.zeros(mech.model.nv), np.zeros(len(mech.actuated))
    with pytest.raises(ParameterError, match="calibrate"):
        solver.lcaba(q_a, v, tau)
    mu = solver.calibrate(q_a, v, tau)
    assert solver.calibrated and (mu is None) == solver.exact
    exact = closedloop.kkt_acceleration(mech, mech.create_data(), q_a, v, solver.generalized_torque(tau))
    assert np.abs(solver.lcaba(q_a, v, tau) - exact).max() <= 1e-8 * max(1.0, np.abs(exact).max())
    assert closedloop.DynamicsSolver(mech, calibrate_at=(q_a, v, tau)).mu == mu
