"""Constrained dynamics of the generic layer: lcaba's damping and guard, inverse dynamics' contract, simulation failures."""

import math

import numpy as np
import pinocchio as pin
import pytest

from rrc_rrs_pin import closedloop
from rrc_rrs_pin.closedloop import ParameterError, SimulationError

from .models import mechanisms
from .models.mujoco_reference import MujocoReference

MUJOCO_TOLERANCE = 1e-6  # relative: the acceptance bound


def _five_bar(tmp_path, distal_mass=40.0):
    spec = mechanisms.five_bar(distal_mass)
    mech = closedloop.load_mechanism(*spec.write(tmp_path), visuals=False)
    guess = pin.neutral(mech.model)
    guess[mech.joint_index_q("left_elbow")], guess[mech.joint_index_q("right_elbow")] = -1.3, 1.3
    return spec, mech, closedloop.assemble(mech, [1.9, 1.2], guess).q


def test_measured_damping_is_right_where_a_fixed_one_is_silently_wrong(tmp_path, rng):
    """With 400-tonne distal links (Delassus eigenvalues ~1e-6), lcaba at the old mu = 1e-3 is off; forward_dynamics is not."""
    spec, mech, q = _five_bar(tmp_path, distal_mass=4e5)
    data = mech.create_data()
    v = closedloop.consistent_velocity(mech, data, q, rng.normal(size=2))
    tau = 1e4 * rng.normal(size=2)
    a_mj = MujocoReference(spec, mech.model).forward(q, v, tau)
    # The fixed damping of the first release: Pinocchio stops at its cap and says nothing.
    fixed = mech.create_data()
    pin.computeJointMinimalOrdering(mech.model, fixed, mech.constraint_models)
    settings = pin.ProximalSettings(1e-13, 1e-3, 100)
    a_fixed = pin.lcaba(mech.model, fixed, q, v, mech.selection.T @ tau, mech.constraint_models, mech.create_constraint_datas(), settings)
    assert settings.iter == 100 and np.abs(a_fixed - a_mj).max() > 1e-2 * np.abs(a_mj).max()
    result = closedloop.forward_dynamics(mech, q, v, tau)
    assert result.mu < 1e-6 and not result.exact  # chosen for this model's scale, and lcaba's answer
    assert np.abs(result.a - a_mj).max() < MUJOCO_TOLERANCE * np.abs(a_mj).max()


def test_a_call_that_stops_at_the_cap_is_redone_exactly(tmp_path, rng):
    """A solver forced to a far too large mu hits lcaba's cap on every call; each answer is the exact KKT one."""
    _, mech, q = _five_bar(tmp_path)
    solver = closedloop.DynamicsSolver(mech, mu=1e6)
    data = mech.create_data()
    for _ in range(3):
        v = closedloop.consistent_velocity(mech, data, q, rng.normal(size=2))
        tau = rng.normal(size=2)
        a = solver.lcaba(q, v, tau)
        exact = closedloop.kkt_acceleration(mech, data, q, v, mech.selection.T @ tau)
        assert np.abs(a - exact).max() < 1e-12 * np.abs(exact).max()
    assert solver.fallbacks == 3


def test_forward_dynamics_refuses_bad_input(tmp_path):
    """Wrong shapes or NaN give ParameterError, not a NaN acceleration."""
    _, mech, q = _five_bar(tmp_path)
    with pytest.raises(ParameterError, match="shapes"):
        closedloop.forward_dynamics(mech, q, np.zeros(4), [1.0])
    with pytest.raises(ParameterError, match="NaN"):
        closedloop.forward_dynamics(mech, q, np.zeros(4), [1.0, np.nan])
    with pytest.raises(ParameterError, match="mu must be > 0"):
        closedloop.DynamicsSolver(mech, mu=0.0)


def test_inverse_dynamics_of_stacked_samples_equals_one_by_one(tmp_path, rng):
    """inverse_dynamics over (N, nq) states returns (N, na) torques equal to the single-state calls."""
    _, mech, q = _five_bar(tmp_path)
    data = mech.create_data()
    vs = [closedloop.consistent_velocity(mech, data, q, rng.normal(size=2)) for _ in range(3)]
    accs = [closedloop.consistent_acceleration(mech, data, q, v, rng.normal(size=2)) for v in vs]
    stacked = closedloop.inverse_dynamics(mech, np.array([q] * 3), np.array(vs), np.array(accs))
    assert stacked.tau.shape == (3, 2) and stacked.reactions.shape == (3, 3)
    for k in range(3):
        assert np.array_equal(closedloop.inverse_dynamics(mech, q, vs[k], accs[k]).tau, stacked.tau[k])


def test_inverse_dynamics_refuses_a_motion_that_breaks_the_closures(tmp_path, rng):
    """An acceleration with J a + Jdot v != 0 is refused with the violation and the fix."""
    _, mech, q = _five_bar(tmp_path)
    data = mech.create_data()
    v = closedloop.consistent_velocity(mech, data, q, [1.0, -1.0])
    a = closedloop.consistent_acceleration(mech, data, q, v, [0.0, 0.0])
    a[mech.passive_v[0]] += 1.0
    with pytest.raises(ParameterError, match=r"not consistent with the closures: \|J a \+ Jdot v\|.*consistent_acceleration"):
        closedloop.inverse_dynamics(mech, q, v, a)
    with pytest.raises(ParameterError, match=r"\|J v\|"):
        closedloop.inverse_dynamics(mech, q, v + 1.0, a)


def test_trajectory_inverse_dynamics_reproduces_the_motion(tmp_path):
    """Torques from theta(t) give back theta_ddot through forward dynamics, on one assembly branch."""
    _, mech, q = _five_bar(tmp_path)
    t = np.linspace(0.0, 1.0, 21)
    omega = 2 * np.pi
    centre, amplitude = np.array([1.9, 1.2]), np.array([0.2, -0.15])
    theta = centre + np.outer(np.sin(omega * t), amplitude)
    theta_dot = np.outer(omega * np.cos(omega * t), amplitude)
    theta_ddot = np.outer(-(omega**2) * np.sin(omega * t), amplitude)
    result = closedloop.trajectory_inverse_dynamics(mech, theta, theta_dot, theta_ddot, q)
    assert result.residual < 1e-10 and result.tau.shape == (21, 2)
    for k in range(0, 21, 5):
        forward = closedloop.forward_dynamics(mech, result.q[k], result.v[k], result.tau[k])
        assert np.abs(forward.theta_ddot - theta_ddot[k]).max() < 1e-8 * max(1.0, np.abs(theta_ddot[k]).max())
    # The elbows never flip: every sample is on the branch of the start.
    elbow = mech.joint_index_q("left_elbow")
    assert np.all(np.sign(result.q[:, elbow]) == np.sign(q[elbow]))


def test_failure_mid_run_reports_the_time_and_keeps_the_motion(tmp_path):
    """A torque law that breaks at t = 0.05 s stops the run in the step that reaches it; the error keeps the motion before."""
    _, mech, q = _five_bar(tmp_path)

    def law(t, q, v):
        return np.array([math.nan, 0.0]) if t >= 0.05 - 1e-12 else np.zeros(2)

    with pytest.raises(SimulationError, match=r"step from t = 0\.049 s to 0\.05 s .*torque law returned") as error:
        closedloop.simulate(mech, q, np.zeros(4), law, dt=1e-3, duration=0.2, method="rk4")  # fixed steps: the step is dt
    partial = error.value.partial
    assert error.value.time == pytest.approx(0.049)
    assert isinstance(error.value.cause, ParameterError)
    assert len(partial.t) == 50 and partial.t[-1] == pytest.approx(0.049)
    assert np.isfinite(partial.q).all() and np.isfinite(partial.v).all()
    assert partial.closure_drift < 1e-8


def test_bad_simulation_settings_are_refused(tmp_path):
    """A bad stabilisation name, step or start gives ParameterError."""
    _, mech, q = _five_bar(tmp_path)

    def law(t, q, v):
        return np.zeros(2)

    with pytest.raises(ParameterError, match="stabilisation 'newton'"):
        closedloop.simulate(mech, q, np.zeros(4), law, dt=1e-3, duration=0.1, stabilisation="newton")
    with pytest.raises(ParameterError, match="dt and duration"):
        closedloop.simulate(mech, q, np.zeros(4), law, dt=0.0, duration=0.1)
    with pytest.raises(ParameterError, match="q0 and v0"):
        closedloop.simulate(mech, q, np.zeros(3), law, dt=1e-3, duration=0.1)
