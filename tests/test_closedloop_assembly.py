"""Assembly: damped Newton nearest the guess, angle wrapping, clear failures; consistent v and a."""

import numpy as np
import pinocchio as pin
import pytest

from rrc_rrs_pin import closedloop
from rrc_rrs_pin.closedloop import ClosureError, ParameterError

from .models import mechanisms

CLOSURE_TOLERANCE = 1e-10  # [m, rad]: the acceptance bound


def _load(tmp_path, builder):
    return closedloop.load_mechanism(*builder().write(tmp_path), visuals=False)


def test_each_guess_gives_its_own_assembly_branch(tmp_path):
    """The four-bar closes in two ways (rocker up or down); each guess yields the branch nearest it."""
    mech = _load(tmp_path, mechanisms.four_bar)
    rocker = mech.joint_index_q("rocker_joint")
    up, down = np.zeros(3), np.zeros(3)
    up[rocker], down[rocker] = 1.3, -1.3
    q_up = closedloop.assemble(mech, [0.5], up).q
    q_down = closedloop.assemble(mech, [0.5], down).q
    data = mech.create_data()
    for q in (q_up, q_down):
        assert np.linalg.norm(closedloop.closure_residual(mech, data, q)) < CLOSURE_TOLERANCE
    assert q_up[rocker] > 0.5 and q_down[rocker] < -0.5  # mirror images about the ground line


def test_angles_are_wrapped_to_the_guess(tmp_path):
    """A guess wound by whole turns gives the same assembly, wound the same way (within pi of the guess)."""
    mech = _load(tmp_path, mechanisms.four_bar)
    guess = np.zeros(3)
    guess[mech.joint_index_q("rocker_joint")] = 1.3
    plain = closedloop.assemble(mech, [0.5], guess).q
    wound = guess.copy()
    wound[mech.joint_index_q("coupler_joint")] += 4 * np.pi
    wound[mech.joint_index_q("rocker_joint")] -= 2 * np.pi
    again = closedloop.assemble(mech, [0.5], wound).q
    assert np.abs(again - wound).max() < np.pi
    turns = (again - plain) / (2 * np.pi)
    assert np.abs(turns - np.round(turns)).max() < 1e-9  # the same configuration, whole turns apart


def test_far_guess_on_the_delta_still_assembles_without_winding(tmp_path):
    """From the neutral guess, arms at 1.1 to 1.3 rad assemble; no ball joint turns by more than a turn."""
    mech = _load(tmp_path, mechanisms.delta)
    assembly = closedloop.assemble(mech, [1.1, 1.3, 1.2])
    assert assembly.residual < CLOSURE_TOLERANCE
    assert np.abs(pin.difference(mech.model, pin.neutral(mech.model), assembly.q)).max() < np.pi


def test_unreachable_theta_names_the_residual_and_the_cause(tmp_path):
    """Cranks pointing away from each other cannot meet: ClosureError with the residual and the closure."""
    mech = _load(tmp_path, mechanisms.five_bar)
    with pytest.raises(ClosureError, match=r"closure residual \S+ stayed above .*closure 'tip' is \S+ apart.*held joints' values are probably outside the workspace") as error:
        closedloop.assemble(mech, [np.pi, 0.0])
    assert error.value.residual > 0.1 and error.value.tolerance == pytest.approx(1e-12)


def test_bad_theta_is_refused(tmp_path):
    """theta of the wrong length, or NaN, raises ParameterError naming the actuated joints."""
    mech = _load(tmp_path, mechanisms.five_bar)
    with pytest.raises(ParameterError, match="left_motor, right_motor"):
        closedloop.assemble(mech, [1.0])
    with pytest.raises(ParameterError, match="finite"):
        closedloop.assemble(mech, [1.0, np.nan])


def test_consistent_velocity_and_acceleration_meet_the_closures(tmp_path, rng):
    """v = G theta_dot has J v = 0; a has J a + Jdot v = 0; finite differences of the assembly confirm v."""
    mech = _load(tmp_path, mechanisms.leg)
    theta = np.array([0.3, -0.6, 0.2, -0.1])
    q = closedloop.assemble(mech, theta).q
    data = mech.create_data()
    theta_dot = rng.normal(size=4)
    v = closedloop.consistent_velocity(mech, data, q, theta_dot)
    a = closedloop.consistent_acceleration(mech, data, q, v, rng.normal(size=4))
    J = closedloop.closure_jacobian(mech, data, q)
    assert np.abs(J @ v).max() < 1e-12
    assert np.abs(J @ a + closedloop.closure_drift(mech, data, q, v)).max() < 1e-10
    # A central difference of assemblies along theta_dot moves like v, up to the (unactuated) rod spins.
    h = 1e-6
    plus = closedloop.assemble(mech, theta + h * theta_dot, q).q
    minus = closedloop.assemble(mech, theta - h * theta_dot, q).q
    v_fd = pin.difference(mech.model, minus, plus) / (2 * h)
    N = closedloop.internal_modes(mech, J)
    spin = np.linalg.lstsq(N, v_fd - v, rcond=None)[0]
    assert np.abs(v_fd - v - N @ spin).max() < 1e-6


def test_closure_jacobian_is_the_derivative_of_the_residual(tmp_path, rng):
    """J (world axes, from Pinocchio's constraint Jacobian) equals finite differences of r(q), 3D and 6D closures."""
    for builder in (mechanisms.rssr, mechanisms.delta):
        mech = _load(tmp_path / builder.__name__, builder)
        data = mech.create_data()
        q = pin.integrate(mech.model, pin.neutral(mech.model), 0.2 * rng.normal(size=mech.model.nv))
        J = closedloop.closure_jacobian(mech, data, q)
        h = 1e-7
        for i in range(mech.model.nv):
            dq = np.zeros(mech.model.nv)
            dq[i] = h
            fd = (closedloop.closure_residual(mech, data, pin.integrate(mech.model, q, dq))
                  - closedloop.closure_residual(mech, data, pin.integrate(mech.model, q, -dq))) / (2 * h)  # fmt: skip
            # Off the closure the 6D Jacobian is the residual's only to first order in the residual itself.
            assert np.abs(fd - J[:, i]).max() < 1e-6 + 0.5 * np.linalg.norm(closedloop.closure_residual(mech, data, q)), (builder.__name__, i)


def test_assemble_reports_how_near_a_direct_singularity_it_is():
    """Assembly.conditioning is s_min/s_max of the passive columns of Pinocchio's own constraint Jacobian (LOCAL
    frames: the same singular values on the closures): 7.5e-8 at the paper mechanism's theta = 0, an assembly at
    a direct singularity, and 1.5e-2 at the paper's start."""
    from rrc_rrs_pin.rrc_rrs import kinematics
    from rrc_rrs_pin.rrc_rrs.model import rrc_rrs_mechanism
    from rrc_rrs_pin.rrc_rrs.trajectory import CycloidTrajectory

    mech = rrc_rrs_mechanism()
    start, _ = kinematics.trajectory_state(mech, CycloidTrajectory(), 0.0)
    for theta, guess in ((np.zeros(3), pin.neutral(mech.model)), (mech.actuator_angles(start), start)):
        assembly = closedloop.assemble(mech, theta, guess)
        data = mech.create_data()
        pin.computeJointJacobians(mech.model, data, assembly.q)
        cdatas = mech.create_constraint_datas()
        for cm, cd in zip(mech.constraint_models, cdatas):
            cm.calc(mech.model, data, cd)
        J = pin.getConstraintsJacobian(mech.model, data, mech.constraint_models, cdatas)[:, mech.passive_v]
        s = np.linalg.svd(J, compute_uv=False)
        rank = int(np.sum(s > 1e-9 * s[0]))
        print(theta, assembly.conditioning, s[rank - 1] / s[0])
        assert assembly.conditioning == pytest.approx(s[rank - 1] / s[0], rel=1e-6)
    assert closedloop.assemble(mech, np.zeros(3)).conditioning < 1e-6
    assert assembly.conditioning > 1e-2
