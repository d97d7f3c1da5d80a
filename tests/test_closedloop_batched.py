"""The generic motion and batched dynamics (closedloop._motion, _batched, batched_inverse_dynamics) on every test mechanism.

References: the per-sample ``inverse_dynamics`` (its own closure Jacobian,
SVD and pseudo-inverse per state, and pin.rnea/crba one by one), MuJoCo's M,
bias and site Jacobians closed by an exact KKT solve (tests/models, from a
hand-written MJCF), and finite differences of the motion.
"""

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from rrc_rrs_pin import closedloop
from rrc_rrs_pin.errors import ClosureError, ParameterError, SingularConfigurationError
from rrc_rrs_pin.rrc_rrs import dynamics, kinematics
from rrc_rrs_pin.rrc_rrs.trajectory import CycloidTrajectory

from .models.mujoco_reference import MujocoReference
from .test_closedloop_mechanisms import CASES, INTERNAL_MODES, case  # noqa: F401 -- case: the assembled mechanisms (a fixture)

SAME_ROUTE_TOLERANCE = 1e-10
"""Batched against per-sample inverse dynamics, relative: the acceptance bound (the same maths, summed in another order)."""

MUJOCO_TOLERANCE = 1e-10
"""Batched torques against MuJoCo's exact KKT route, relative: the acceptance bound."""

ASSEMBLY_TOLERANCE = 1e-10
"""Closure residual of every sample [m, rad]: the acceptance bound."""

CONSISTENCY_TOLERANCE = 1e-9
"""|J v| and |J a + Jdot v| relative to their terms: far below the 1e-7 inverse_dynamics accepts."""

FD_STEP = 1e-4
"""Time step of the central differences [s]."""

FD_TOLERANCE = 1e-6
"""Central differences against v and a, relative: O(FD_STEP^2) truncation plus rounding over FD_STEP."""

MODE_TOLERANCE = 1e-10
"""N^T (M a + h) relative to rnea at the corrected a: one stacked k x k solve, well conditioned."""

INERTIA_TOLERANCE = 1e-9
"""J-hat against the inverse of MuJoCo's d theta_ddot / d tau, relative: two exact solves, conditioned by J-hat."""


def _trajectory(mech, theta0, t):
    """A smooth actuator trajectory around theta0 and its exact rates and accelerations, shape (N, na) each."""
    na = len(mech.actuated)
    amplitude, omega, phase = 0.08, 2.0 * np.pi, np.linspace(0.0, 1.5, na)
    arg = omega * t[:, None] + phase
    theta = np.asarray(theta0) + amplitude * np.sin(arg)
    return theta, amplitude * omega * np.cos(arg), -amplitude * omega**2 * np.sin(arg)


def _motion(case, t):  # noqa: F811
    name, _, mech, assembly = case
    return closedloop.actuated_motion(mech, *_trajectory(mech, CASES[name][2], t), q_guess=assembly.q, t=t)


@pytest.fixture(scope="module")
def motion(case):  # noqa: F811
    return _motion(case, np.linspace(0.0, 1.0, 41))


def test_actuated_motion_is_on_the_closures_and_follows_theta(case, motion):  # noqa: F811
    """Every sample assembles (residual <= 1e-10), S q = theta, S v = theta_dot, S a = theta_ddot, J v = 0, J a + Jdot v = 0."""
    name, _, mech, _ = case
    theta, theta_dot, theta_ddot = _trajectory(mech, CASES[name][2], motion.t)
    data = mech.create_data()
    assert motion.residual <= ASSEMBLY_TOLERANCE
    assert np.array_equal(mech.actuator_angles(motion.q), theta)
    np.testing.assert_allclose(motion.v[:, mech.actuated_v], theta_dot, rtol=0, atol=1e-14)
    np.testing.assert_allclose(motion.a[:, mech.actuated_v], theta_ddot, rtol=0, atol=1e-13)
    assert motion.internal_modes == INTERNAL_MODES[name]
    for q, v, a, J in zip(motion.q, motion.v, motion.a, motion.J):
        assert np.linalg.norm(closedloop.closure_residual(mech, data, q)) <= ASSEMBLY_TOLERANCE
        assert np.abs(J - closedloop.closure_jacobian(mech, data, q)).max() == 0.0
        drift = closedloop.closure_drift(mech, data, q, v)
        assert np.abs(J @ v).max() <= CONSISTENCY_TOLERANCE * np.abs(J).max() * np.abs(v).max()
        assert np.abs(J @ a + drift).max() <= CONSISTENCY_TOLERANCE * max(np.abs(J).max() * np.abs(a).max(), np.abs(drift).max())


def _without_modes(x, N):
    return x - N @ (N.T @ x) if N is not None else x


def test_velocity_and_acceleration_are_the_time_derivatives(case):  # noqa: F811
    """v is the central difference of q and a that of v, up to the internal modes (which the motion leaves at rest)."""
    _, _, mech, _ = case
    h = FD_STEP
    m = _motion(case, np.array([0.3 - h, 0.3, 0.3 + h]))
    N = None if m.modes is None else m.modes[1]
    dq = pin.difference(mech.model, m.q[0], m.q[2]) / (2 * h)
    dv = (m.v[2] - m.v[0]) / (2 * h)
    assert np.abs(_without_modes(dq - m.v[1], N)).max() <= FD_TOLERANCE * np.abs(m.v[1]).max()
    assert np.abs(_without_modes(dv - m.a[1], N)).max() <= FD_TOLERANCE * np.abs(m.a[1]).max()


def test_batched_inverse_dynamics_equals_the_per_sample_route(case, motion):  # noqa: F811
    """Torques, minimum-norm reactions and the mode-corrected a equal inverse_dynamics' on the same states."""
    name, _, mech, _ = case
    batched = closedloop.batched_inverse_dynamics(mech, motion, reactions=True)
    single = closedloop.inverse_dynamics(mech, motion.q, motion.v, motion.a)
    for field in ("tau", "reactions", "a"):
        got, expected = getattr(batched, field), getattr(single, field)
        error = np.abs(got - expected).max() / np.abs(expected).max()
        print(f"{name}: {field} batched vs per sample {error:.1e}")
        assert error <= SAME_ROUTE_TOLERANCE, field
    assert batched.internal_modes == single.internal_modes == INTERNAL_MODES[name]


def test_batched_torques_equal_mujocos_kkt_route(case, motion):  # noqa: F811
    """tau equals MuJoCo's least-squares S^T tau + J^T lam = M a + bias at the corrected a (nothing from Pinocchio)."""
    name, spec, mech, _ = case
    reference = MujocoReference(spec, mech.model)
    batched = closedloop.batched_inverse_dynamics(mech, motion)
    worst = 0.0
    for k in range(0, len(motion), 8):
        tau_mj = reference.inverse(motion.q[k], motion.v[k], batched.a[k])
        worst = max(worst, np.abs(batched.tau[k] - tau_mj).max() / np.abs(tau_mj).max())
    print(f"{name}: batched tau vs MuJoCo KKT, relative {worst:.1e}")
    assert worst <= MUJOCO_TOLERANCE


def test_the_motion_and_the_correction_obey_the_internal_modes_dynamics(case, motion):  # noqa: F811
    """N^T (M a + h) = 0 (rnea per sample) at actuated_motion's a, and at the a batched_inverse_dynamics corrects.

    The correction runs on a Motion whose modes are not resolved: the
    minimum-norm consistent accelerations, which break the modes' equation.
    """
    name, _, mech, _ = case
    data = mech.create_data()
    modes = motion.modes if motion.modes is not None else np.zeros((len(motion), mech.model.nv, 0))
    assert modes.shape[2] == INTERNAL_MODES[name] and motion.modes_resolved == bool(INTERNAL_MODES[name])
    theta_ddot = _trajectory(mech, CASES[name][2], motion.t)[2]
    plain = np.array([closedloop.consistent_acceleration(mech, data, q, v, dd) for q, v, dd in zip(motion.q, motion.v, theta_ddot)])
    unresolved = dataclasses.replace(motion, a=plain, modes_resolved=False)
    corrected = closedloop.batched_inverse_dynamics(mech, unresolved)
    for a in (motion.a, corrected.a):
        for q, v, ak, N in zip(motion.q, motion.v, a, modes):
            generalized = pin.rnea(mech.model, data, q, v, ak)
            assert np.abs(N.T @ generalized).max(initial=0.0) <= MODE_TOLERANCE * np.abs(generalized).max()
    assert np.abs(corrected.a - motion.a).max() <= SAME_ROUTE_TOLERANCE * np.abs(motion.a).max()
    resolved_tau = closedloop.batched_inverse_dynamics(mech, motion).tau
    assert np.abs(corrected.tau - resolved_tau).max() <= SAME_ROUTE_TOLERANCE * np.abs(resolved_tau).max()
    if modes.shape[2]:  # the minimum-norm a breaks it (by 5e-7 on the light delta rods): the check can fail
        generalized = pin.rnea(mech.model, data, motion.q[0], motion.v[0], plain[0])
        assert np.abs(modes[0].T @ generalized).max() > 100 * MODE_TOLERANCE * np.abs(generalized).max()


def test_generalized_inertia_inverts_mujocos_forward_dynamics(case, motion):  # noqa: F811
    """J-hat (theta_ddot(tau) - theta_ddot(0)) = tau at rest, theta_ddot from MuJoCo's exact KKT forward dynamics."""
    name, spec, mech, _ = case
    reference = MujocoReference(spec, mech.model)
    J_hat = closedloop.generalized_inertia(mech, motion)
    assert np.abs(J_hat - np.swapaxes(J_hat, 1, 2)).max() == 0.0
    rest = np.zeros(mech.model.nv)
    worst = 0.0
    for k in range(0, len(motion), 10):
        at_rest = reference.forward(motion.q[k], rest, np.zeros(len(mech.actuated)))[mech.actuated_v]
        for tau in np.eye(len(mech.actuated)):
            response = reference.forward(motion.q[k], rest, tau)[mech.actuated_v] - at_rest
            worst = max(worst, np.abs(J_hat[k] @ response - tau).max())
    print(f"{name}: J-hat vs MuJoCo's inverse, {worst:.1e}")
    assert worst <= INERTIA_TOLERANCE
    assert np.all(np.linalg.eigvalsh(J_hat) > 0)


def test_generalized_inertia_is_the_schur_complement_of_crba(case, motion):  # noqa: F811
    """J-hat = G^T M G - G^T M N (N^T M N)^-1 N^T M G with M from pin.crba sample by sample (G^T M G without modes)."""
    _, _, mech, _ = case
    J_hat = closedloop.generalized_inertia(mech, motion)
    data = mech.create_data()
    modes = motion.modes if motion.modes is not None else np.zeros((len(motion), mech.model.nv, 0))
    for k, (q, G, N) in enumerate(zip(motion.q, motion.G, modes)):
        upper = pin.crba(mech.model, data, q)
        M = np.triu(upper) + np.triu(upper, 1).T
        expected = G.T @ M @ G
        if N.shape[1]:
            expected -= G.T @ M @ N @ np.linalg.solve(N.T @ M @ N, N.T @ M @ G)
        assert np.abs(J_hat[k] - expected).max() <= SAME_ROUTE_TOLERANCE * np.abs(J_hat[k]).max()


def test_trajectory_inverse_dynamics_is_the_motion_and_the_batched_route(case):  # noqa: F811
    """trajectory_inverse_dynamics returns the actuated motion's q, v and the batched torques and reactions."""
    name, _, mech, assembly = case
    t = np.linspace(0.0, 0.5, 11)
    theta, theta_dot, theta_ddot = _trajectory(mech, CASES[name][2], t)
    result = closedloop.trajectory_inverse_dynamics(mech, theta, theta_dot, theta_ddot, assembly.q)
    single = closedloop.inverse_dynamics(mech, result.q, result.v, result.motion.a)
    assert np.abs(result.tau - single.tau).max() <= SAME_ROUTE_TOLERANCE * np.abs(single.tau).max()
    assert np.abs(result.reactions - single.reactions).max() <= SAME_ROUTE_TOLERANCE * np.abs(single.reactions).max()
    assert result.residual <= ASSEMBLY_TOLERANCE


def test_motion_slices_keep_the_sample_axis(case, motion):  # noqa: F811
    """motion[k] and motion[a:b] are Motions of 1 and b - a samples, every per-sample field sliced alike."""
    _, _, mech, _ = case
    one, some = motion[3], motion[2:7]
    assert len(one) == 1 and len(some) == 5
    assert np.array_equal(one.q[0], motion.q[3]) and np.array_equal(some.G, motion.G[2:7]) and np.array_equal(some.t, motion.t[2:7])
    assert np.array_equal(some.J, motion.J[2:7]) and some.internal_modes == motion.internal_modes
    np.testing.assert_array_equal(
        closedloop.batched_inverse_dynamics(mech, some).tau, closedloop.batched_inverse_dynamics(mech, motion).tau[2:7]
    )


def test_workspace_threads_and_gravity(case, motion):  # noqa: F811
    """One and two threads agree to the last bit; a gravity change after the workspace was built is picked up."""
    _, _, mech, _ = case
    one, two = closedloop.DynamicsWorkspace(mech, 1), closedloop.DynamicsWorkspace(mech, 2)
    tau1 = closedloop.batched_inverse_dynamics(mech, motion, workspace=one).tau
    np.testing.assert_array_equal(tau1, closedloop.batched_inverse_dynamics(mech, motion, workspace=two).tau)
    saved = mech.model.gravity.copy()
    try:
        mech.model.gravity = pin.Motion(np.array([0.0, 0.0, -3.0, 0.0, 0.0, 0.0]))
        expected = closedloop.inverse_dynamics(mech, motion.q, motion.v, motion.a).tau
        got = closedloop.batched_inverse_dynamics(mech, motion, workspace=one).tau
    finally:
        mech.model.gravity = saved
    assert np.abs(got - tau1).max() > 1e-6  # gravity matters here, so the check can fail
    assert np.abs(got - expected).max() <= SAME_ROUTE_TOLERANCE * np.abs(expected).max()


def test_bad_inputs_are_one_line_errors(case, motion):  # noqa: F811
    """Wrong shapes, NaN, a bad t, bad threads, a bad Motion and a foreign workspace are one-line errors."""
    _, _, mech, _ = case
    na = len(mech.actuated)
    with pytest.raises(ParameterError, match=rf"must all have shape \(N, {na}\)"):
        closedloop.actuated_motion(mech, np.zeros((3, na + 1)), np.zeros((3, na + 1)), np.zeros((3, na + 1)))
    with pytest.raises(ParameterError, match="NaN or infinity"):
        closedloop.actuated_motion(mech, np.full((2, na), np.nan), np.zeros((2, na)), np.zeros((2, na)))
    with pytest.raises(ParameterError, match=r"t must have shape \(2,\)"):
        closedloop.actuated_motion(mech, np.zeros((2, na)), np.zeros((2, na)), np.zeros((2, na)), t=[0.0])
    with pytest.raises(ParameterError, match="threads must be an integer >= 1, got 0"):
        closedloop.DynamicsWorkspace(mech, 0)
    with pytest.raises(ParameterError, match="Motion.G has shape"):
        closedloop.Motion(motion.q, motion.v, motion.a, motion.G[:-1])
    other = dataclasses.replace(mech)  # the same tree, another Mechanism
    with pytest.raises(ParameterError, match="workspace was built for another mechanism"):
        closedloop.batched_inverse_dynamics(mech, motion, workspace=closedloop.DynamicsWorkspace(other))
    if motion.internal_modes:  # a Motion that leaves its internal modes out cannot give determined reactions
        with pytest.raises(SingularConfigurationError, match="do not balance the passive joints at sample 0"):
            closedloop.batched_inverse_dynamics(mech, dataclasses.replace(motion, modes=None), reactions=True)


def test_a_sample_that_does_not_assemble_is_named(tmp_path):
    """A jump out of the ankle leg's workspace at the third sample is a ClosureError naming sample 2 and its theta."""
    builder, _, theta0, _ = CASES["leg"]
    mech = closedloop.load_mechanism(*builder().write(tmp_path), visuals=False)
    q = closedloop.assemble(mech, theta0).q
    theta = np.array([theta0] * 3, dtype=float)
    theta[2] += 1.0  # measured: +1.0 rad on every actuator leaves the workspace
    with pytest.raises(ClosureError, match=r"sample 2 \(theta = \[1.3, 0.4, 1.2, 0.9\]\): assembly failed"):
        closedloop.actuated_motion(mech, theta, np.zeros_like(theta), np.zeros_like(theta), q_guess=q)


def test_driving_torques_take_any_mechanisms_motion(case, motion):  # noqa: F811
    """The 2-RRC/1-RRS's driving_torques and generalized_inertia are the generic routes on another mechanism's Motion."""
    _, _, mech, _ = case
    workspace = closedloop.DynamicsWorkspace(mech)
    fast = dynamics.driving_torques(mech, motion, workspace=workspace, reactions=True)
    generic = closedloop.batched_inverse_dynamics(mech, motion, workspace=workspace, reactions=True)
    np.testing.assert_array_equal(fast.tau, generic.tau)
    np.testing.assert_array_equal(fast.reactions, generic.reactions)
    np.testing.assert_array_equal(dynamics.generalized_inertia(mech, motion), closedloop.generalized_inertia(mech, motion))


def test_the_closed_form_motion_plugs_into_the_generic_routes(mech):
    """On the 2-RRC/1-RRS, the generic batched routes on its TreeMotion equal those on the generic actuated motion."""
    trajectory = CycloidTrajectory()
    samples = trajectory.sample(np.linspace(0.5, 2.5, 21))
    closed = kinematics.motion(mech, samples)
    assert isinstance(closed, closedloop.Motion) and closed.internal_modes == 0
    generic = closedloop.actuated_motion(mech, closed.theta, closed.theta_dot, closed.theta_ddot, q_guess=closed.q[0])
    assert np.abs(generic.q - closed.q).max() < 1e-9 and np.abs(generic.G - closed.G).max() < 1e-9
    tau_closed = closedloop.batched_inverse_dynamics(mech, closed).tau
    tau_generic = closedloop.batched_inverse_dynamics(mech, generic, reactions=True)
    assert np.abs(tau_closed - tau_generic.tau).max() <= 1e-8 * np.abs(tau_closed).max()
    lam_closed = dynamics.driving_torques(mech, closed, reactions=True).reactions
    assert np.abs(lam_closed - tau_generic.reactions).max() <= 1e-8 * np.abs(lam_closed).max()
    J_closed, J_generic = closedloop.generalized_inertia(mech, closed), closedloop.generalized_inertia(mech, generic)
    assert np.abs(J_closed - J_generic).max() <= 1e-8 * np.abs(J_closed).max()
