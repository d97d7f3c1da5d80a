"""Constrained dynamics: inverse dynamics, forward dynamics, simulation, statics and energy."""

import numpy as np
import pytest

from rrc_rrs_pin import closedloop
from rrc_rrs_pin.rrc_rrs import dynamics, kinematics
from rrc_rrs_pin.rrc_rrs.trajectory import CycloidTrajectory, PeriodicScreening, PoseSamples
from .models.welded_arm import welded_arm
from rrc_rrs_pin.rrc_rrs.working_modes import WorkingMode

from .conftest import random_poses

FD_ID_TOLERANCE = 1e-8  # relative: the acceptance bound; lcaba is measured at ~1e-12 with mu = 1e-3
LCABA_VS_CONSTRAINT_DYNAMICS = 1e-8  # relative: two Pinocchio solvers of the same KKT system
TRACKING_TOLERANCE = 1e-6  # [rad]: the acceptance bound under computed torque + PD at 1 ms
DRIFT_TOLERANCE = 1e-9  # [m, rad]: the acceptance bound on closure drift


def static_samples(pose) -> PoseSamples:
    pose = np.atleast_2d(pose)
    return PoseSamples(np.zeros(len(pose)), pose, np.zeros_like(pose), np.zeros_like(pose))


def test_static_torque_equals_virtual_work(mech):
    """At rest with gamma = 0, tau equals the hand derivation by virtual work.

    By virtual work, tau . d_theta = dV for every virtual motion of the closed
    mechanism, V = g sum m z_com. At gamma = 0 three independent virtual
    motions move each leg's tip purely along u or w:
      - d_x_p: leg 1's tip moves by (d_x, 0); legs 2 and 3 do not move (their
        sleeves slide along X); the platform's centre does not rise.
      - d_z_p: every tip moves by (0, d_z); the platform rises by d_z.
      - d_gamma: tip 2 moves by (0, +b4), tip 3 by (0, -b4); P stays put.
    For a 2R leg whose tip moves by (du, dw), the law of sines gives
      d_theta = (cos(a) du + sin(a) dw) / (l1 sin(a - t)),
      d_alpha = -(cos(t) du + sin(t) dw) / (l2 sin(a - t)),
    and its links' centres rise by l1/2 cos(t) d_theta and
    l1 cos(t) d_theta + l2/2 cos(a) d_alpha. Three motions, three equations.
    """
    p = mech.params
    pose = np.array([0.02, 0.23, 0.0])
    theta, alpha = kinematics.solve_legs(p, pose)
    l1 = np.array([p.l11, p.l21, p.l31])
    l2 = np.array([p.l12, p.l22, p.l32])
    m1 = np.array([p.m11, p.m21, p.m31])
    m2 = np.array([p.m12, p.m22, p.m32])
    s = np.sin(alpha - theta)
    tips = {  # per virtual motion: (du, dw) of each leg's tip, and the rise of P
        "x_p": (np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 0.0]]), 0.0),
        "z_p": (np.array([[0.0, 1.0], [0.0, 1.0], [0.0, 1.0]]), 1.0),
        "gamma": (np.array([[0.0, 0.0], [0.0, p.b4], [0.0, -p.b4]]), 0.0),
    }
    rows, rhs = [], []
    for du_dw, rise in tips.values():
        du, dw = du_dw[:, 0], du_dw[:, 1]
        d_theta = (np.cos(alpha) * du + np.sin(alpha) * dw) / (l1 * s)
        d_alpha = -(np.cos(theta) * du + np.sin(theta) * dw) / (l2 * s)
        dV = p.g * (np.sum(m1 * l1 / 2 * np.cos(theta) * d_theta + m2 * (l1 * np.cos(theta) * d_theta + l2 / 2 * np.cos(alpha) * d_alpha)) + p.m0 * rise)
        rows.append(d_theta)
        rhs.append(dV)
    tau_hand = np.linalg.solve(np.array(rows), np.array(rhs))
    tau = dynamics.driving_torques(mech, static_samples(pose)).tau[0]
    assert np.abs(tau - tau_hand).max() < 1e-12 * np.abs(tau_hand).max()
    # And a sanity anchor on the magnitude: leg 1 carries little of the 83 N platform.
    assert abs(tau[0]) < abs(tau[1]) and abs(tau[0]) < abs(tau[2])


def test_gravity_torques_scale_with_g(mech):
    """Static torques are linear in g: g = 0 gives zero torque at rest."""
    from rrc_rrs_pin.rrc_rrs.model import rrc_rrs_mechanism

    zero_g = rrc_rrs_mechanism(mech.params.replace(g=0.0))
    tau = dynamics.driving_torques(zero_g, static_samples([0.0, 0.24, 0.1])).tau
    assert np.abs(tau).max() < 1e-14


@pytest.mark.parametrize("mode", [WorkingMode.from_name(n) for n in ("RRR", "LRL", "RLL")], ids=str)
def test_lcaba_of_the_inverse_dynamics_torques_returns_the_acceleration(mech, rng, mode):
    """FD(ID): lcaba given S^T tau returns the a that produced tau, and agrees with constraintDynamics."""
    poses = random_poses(rng, 6)
    pose_dot = rng.normal(0, [0.3, 0.3, 2.0], (6, 3))
    pose_ddot = rng.normal(0, [5.0, 5.0, 30.0], (6, 3))
    inverse = dynamics.driving_torques(mech, PoseSamples(np.zeros(6), poses, pose_dot, pose_ddot), mode)
    solver = dynamics.DynamicsSolver(mech, calibrate_at=(inverse.motion.q[0], inverse.motion.v[0], inverse.tau[0]))
    for q, v, a, tau in zip(inverse.motion.q, inverse.motion.v, inverse.motion.a, inverse.tau):
        a_lcaba = solver.lcaba(q, v, tau)
        assert np.abs(a_lcaba - a).max() < FD_ID_TOLERANCE * np.abs(a).max()
        a_cd = solver.constraint_dynamics(q, v, tau)
        assert np.abs(a_cd - a_lcaba).max() < LCABA_VS_CONSTRAINT_DYNAMICS * np.abs(a).max()


def test_trajectory_torques_equal_generic_numerical_route(mech, paper_samples):
    """The analytic-G fast path equals the generic route (G from the closure Jacobian), stacked over samples."""
    inverse = dynamics.driving_torques(mech, paper_samples, reactions=True)
    m, k = inverse.motion, [0, 60, 130, 200]
    generic = closedloop.inverse_dynamics(mech, m.q[k], m.v[k], m.a[k])
    assert generic.tau.shape == (4, 3) and generic.internal_modes == 0
    assert np.abs(generic.tau - inverse.tau[k]).max() < 1e-12 * np.abs(inverse.tau[k]).max()
    assert np.allclose(generic.reactions, inverse.reactions[k], rtol=0, atol=1e-9)
    assert np.array_equal(generic.a, m.a[k])  # no internal modes: the given a is used as it is


def test_reactions_balance_and_indeterminate_moments_are_zero(mech, paper_samples):
    """J_c^T lam = rnea - S^T tau holds; the weld's moments about Y and Z (indeterminate) are 0 in min-norm."""
    import pinocchio as pin

    inverse = dynamics.driving_torques(mech, paper_samples, reactions=True)
    data = mech.create_data()
    for k in (10, 100, 190):
        m = inverse.motion
        J = closedloop.closure_jacobian(mech, data, m.q[k])
        generalized = pin.rnea(mech.model, data, m.q[k], m.v[k], m.a[k])
        assert np.abs(J.T @ inverse.reactions[k] + mech.selection.T @ inverse.tau[k] - generalized).max() < 1e-10
        assert np.abs(inverse.reactions[k][7:]).max() == 0.0
        # The zero rows are exactly the ones no joint of the tree moves.
        assert np.abs(J[7:]).max() == 0.0


def test_actuator_state_inverse_dynamics_matches_pose_route(mech):
    """driving_torques_from_actuators(theta, theta_dot, theta_ddot) equals the pose route."""
    trajectory = PeriodicScreening()
    s = trajectory.sample([1.3])
    inverse = dynamics.driving_torques(mech, s)
    legs = inverse.motion.legs
    again = dynamics.driving_torques_from_actuators(mech, legs.theta[0], legs.theta_dot[0], legs.theta_ddot[0])
    assert np.abs(again.tau - inverse.tau).max() < 1e-9 * np.abs(inverse.tau).max()


def test_generalized_inertia_is_symmetric_positive_definite(mech, paper_samples):
    """J-hat = G^T M G is symmetric positive definite, with J12, J13 negative along the example (SPEC)."""
    J_hat = dynamics.generalized_inertia(mech, paper_samples.pose)
    # From the kinematics' motion object, nothing re-solved, the same J-hat.
    motion = kinematics.motion(mech, paper_samples)
    assert np.array_equal(dynamics.generalized_inertia(mech, motion), J_hat)
    assert np.array_equal(dynamics.driving_torques(mech, motion).tau, dynamics.driving_torques(mech, paper_samples).tau)
    assert np.abs(J_hat - np.swapaxes(J_hat, 1, 2)).max() < 1e-15
    assert np.all(np.linalg.eigvalsh(J_hat) > 0)
    entries = dynamics.inertia_entries(J_hat)
    assert np.all(entries[:, 3] < 0) and np.all(entries[:, 4] < 0)


def test_kinetic_energy_of_the_tree_equals_theta_form(mech, rng):
    """T = 1/2 v^T M v of the tree equals 1/2 theta_dot^T J-hat theta_dot."""
    import pinocchio as pin

    data = mech.create_data()
    for pose in random_poses(rng, 5):
        theta_dot = rng.normal(size=3)
        G = kinematics.closed_form_velocity_basis(mech, pose)
        q = kinematics.inverse_kinematics(mech, pose).q
        T_tree = pin.computeKineticEnergy(mech.model, data, q, G @ theta_dot)
        T_theta = 0.5 * theta_dot @ dynamics.generalized_inertia(mech, pose) @ theta_dot
        assert T_tree == pytest.approx(T_theta, rel=1e-13)


@pytest.fixture(scope="module")
def tracking_run(mech):
    """Computed torque + PD (Kp 400, Kd 20) at 1 ms over the whole paper trajectory."""
    trajectory = CycloidTrajectory()
    dt = 1e-3
    law = dynamics.computed_torque(mech, trajectory, dt)
    q0, v0 = kinematics.trajectory_state(mech, trajectory, 0.0)
    sim = dynamics.simulate(mech, q0, v0, law, dt=dt, duration=trajectory.duration)
    return trajectory, sim


def test_computed_torque_tracks_the_paper_trajectory(mech, tracking_run):
    """Theta error < 1e-6 rad and closure drift < 1e-9 over 20 s at 1 ms."""
    trajectory, sim = tracking_run
    theta_ref = kinematics.solve_legs(mech.params, trajectory.sample(sim.t).pose)[0]
    error = np.abs(dynamics.actuator_angles(mech, sim.q) - theta_ref).max()
    print(f"tracking error {error:.3g} rad, closure drift {sim.closure_drift:.3g}, RK4 step drift {sim.step_drift:.3g}")
    assert error < TRACKING_TOLERANCE
    assert sim.closure_drift < DRIFT_TOLERANCE
    assert len(sim.t) == 20001


def test_open_loop_replay_tracks_for_half_a_second(mech):
    """Feed-forward torques alone track for >= 0.5 s before the gravity instability grows."""
    trajectory = CycloidTrajectory()
    dt = 1e-3
    law = dynamics.computed_torque(mech, trajectory, dt, kp=0.0, kd=0.0, duration=1.0)
    q0, v0 = kinematics.trajectory_state(mech, trajectory, 0.0)
    sim = dynamics.simulate(mech, q0, v0, law, dt=dt, duration=1.0)
    theta_ref = kinematics.solve_legs(mech.params, trajectory.sample(sim.t).pose)[0]
    error = np.abs(dynamics.actuator_angles(mech, sim.q) - theta_ref).max(axis=1)
    print(f"open-loop theta error: {error[500]:.3g} rad at 0.5 s, {error[-1]:.3g} rad at 1 s")
    assert error[500] < TRACKING_TOLERANCE


def test_passive_motion_conserves_energy(mech):
    """With tau = 0, T + V is conserved along a 0.1 s fall from a moving start (drift reported)."""
    q0, v0 = kinematics.trajectory_state(mech, PeriodicScreening(), 0.8)
    sim = dynamics.simulate(mech, q0, v0, lambda t, q, v: np.zeros(3), dt=5e-4, duration=0.1)
    energy = dynamics.mechanical_energy(mech, sim.q, sim.v)
    kinetic_swing = np.ptp(energy - dynamics.mechanical_energy(mech, sim.q, 0 * sim.v))
    drift = np.abs(energy - energy[0]).max()
    print(f"T + V drift {drift:.3g} J over a kinetic-energy swing of {kinetic_swing:.3g} J")
    assert kinetic_swing > 1.0  # the test is not trivially at rest
    assert drift < 1e-8 * kinetic_swing


def test_unstabilised_rk4_drifts_and_projection_removes_it(mech):
    """Without projection the closure drifts by RK4's truncation error; with it the drift stays at rounding."""
    trajectory = PeriodicScreening()
    dt = 2e-3
    law = dynamics.computed_torque(mech, trajectory, dt, duration=0.4)
    q0, v0 = kinematics.trajectory_state(mech, trajectory, 0.0)
    free = dynamics.simulate(mech, q0, v0, law, dt=dt, duration=0.4, stabilisation="none", method="rk4")
    held = dynamics.simulate(mech, q0, v0, law, dt=dt, duration=0.4, projection_tolerance=1e-12, method="rk4")
    assert free.closure_drift > 1e-13 and held.closure_drift < 1e-12


def test_welded_arm_passes_fd_of_id(rng):
    """The xArm7 from example-robot-data, hand welded to the world: lcaba(ID(a)) = a."""
    mech, q0 = welded_arm()
    data = mech.create_data()
    assert mech.model.nv - closedloop.numerical_rank(closedloop.closure_jacobian(mech, data, q0)) == 1
    solver = dynamics.DynamicsSolver(mech, calibrate_at=(q0, np.zeros(mech.model.nv), np.zeros(len(mech.actuated))))
    for theta_dot, theta_ddot in rng.normal(size=(4, 2)):
        J = closedloop.closure_jacobian(mech, data, q0)
        v = closedloop.velocity_basis(mech, J) @ [theta_dot]
        a = closedloop.consistent_acceleration(mech, data, q0, v, [theta_ddot])
        inverse = closedloop.inverse_dynamics(mech, q0, v, a)
        a_lcaba = solver.lcaba(q0, v, inverse.tau)
        assert np.abs(a_lcaba - a).max() < FD_ID_TOLERANCE * max(1.0, np.abs(a).max())
        assert np.abs(solver.constraint_dynamics(q0, v, inverse.tau) - a_lcaba).max() < LCABA_VS_CONSTRAINT_DYNAMICS * max(1.0, np.abs(a).max())


def test_bad_proximal_mu_is_rejected(mech):
    """mu = 0 would make lcaba return NaN on redundant rows; it is refused up front."""
    from rrc_rrs_pin.errors import ParameterError

    with pytest.raises(ParameterError, match="mu must be > 0"):
        dynamics.DynamicsSolver(mech, mu=0.0)


# --- Pinocchio against the paper's Lagrangian (tests.oracles.lagrange, written from Eq. 16-28) ---

LAGRANGE_TORQUE_TOLERANCE = 1e-8  # relative: the acceptance bound; two exact routes, rounding ~1e-13
LAGRANGE_INERTIA_TOLERANCE = 1e-10  # [kg m^2]: the acceptance bound


@pytest.mark.parametrize("mode", [WorkingMode.from_name(n) for n in ("RRR", "LRL", "RLL", "LLL")], ids=str)
def test_generalized_inertia_equals_the_papers_eq25(mech, paper_samples, mode):
    """Pinocchio's G^T M G equals the paper's J-hat (Eq. 25) along the example, in several modes."""
    from tests.oracles import lagrange

    J_pin = dynamics.generalized_inertia(mech, paper_samples.pose, mode)
    J_paper = lagrange.lagrangian_inertia(mech.params, paper_samples.pose, mode)
    assert np.abs(J_pin - J_paper).max() < LAGRANGE_INERTIA_TOLERANCE


def test_torques_equal_the_papers_lagrangian_on_the_example(mech, paper_samples):
    """Pinocchio's constrained RNEA torques equal Eq. 26-28 along the paper's trajectory."""
    from tests.oracles import lagrange

    inverse = dynamics.driving_torques(mech, paper_samples)
    legs = inverse.motion.legs
    tau_paper = lagrange.lagrangian_torques(mech.params, paper_samples.pose, legs.theta_dot, legs.theta_ddot)
    assert np.abs(inverse.tau - tau_paper).max() < LAGRANGE_TORQUE_TOLERANCE * np.abs(tau_paper).max()


@pytest.mark.parametrize("mode", [WorkingMode.from_name(n) for n in ("RRR", "RLR", "LLR")], ids=str)
def test_torques_equal_the_papers_lagrangian_at_fast_random_states(mech, rng, mode):
    """At seeded random fast states, where the velocity terms are large, Pinocchio equals Eq. 26-28."""
    from tests.oracles import lagrange

    n = 20
    poses = random_poses(rng, n)
    theta_dot = rng.normal(0, 4.0, (n, 3))
    theta_ddot = rng.normal(0, 40.0, (n, 3))
    pose_dot = kinematics.platform_rates(mech.params, poses, theta_dot, mode)
    pose_ddot = kinematics.platform_accelerations(mech.params, poses, pose_dot, theta_ddot, mode)
    inverse = dynamics.driving_torques(mech, PoseSamples(np.zeros(n), poses, pose_dot, pose_ddot), mode)
    tau_paper = lagrange.lagrangian_torques(mech.params, poses, theta_dot, theta_ddot, mode)
    velocity_part = lagrange.velocity_torques(mech.params, poses, theta_dot, mode)
    assert np.abs(velocity_part).max() > 0.1 * np.abs(tau_paper).max()  # the Coriolis terms matter here
    assert np.abs(inverse.tau - tau_paper).max() < LAGRANGE_TORQUE_TOLERANCE * np.abs(tau_paper).max()


def test_pinocchio_energy_equals_the_papers_t_plus_v(mech, rng):
    """Pinocchio's T + V of the tree equals the paper's Eq. 23-24 at random states."""
    from tests.oracles import lagrange

    poses = random_poses(rng, 5)
    theta_dot = rng.normal(0, 2.0, (5, 3))
    G = kinematics.closed_form_velocity_basis(mech, poses)
    q = kinematics.inverse_kinematics(mech, poses).q
    energy_pin = dynamics.mechanical_energy(mech, q, np.einsum("nvj,nj->nv", G, theta_dot))
    energy_paper = lagrange.kinetic_energy(mech.params, poses, theta_dot) + lagrange.potential_energy(mech.params, poses)
    assert np.abs(energy_pin - energy_paper).max() < 1e-12 * np.abs(energy_paper).max()


def test_baumgarte_stabilisation_bounds_the_drift(mech):
    """Baumgarte feedback (through constraintDynamics) keeps the drift far below the unstabilised one."""
    trajectory = PeriodicScreening()
    dt = 4e-3
    law = dynamics.computed_torque(mech, trajectory, dt, duration=1.0)
    q0, v0 = kinematics.trajectory_state(mech, trajectory, 0.0)
    runs = {
        name: dynamics.simulate(mech, q0, v0, law, dt=dt, duration=1.0, stabilisation=name, projection_tolerance=1e-12)
        for name in ("none", "baumgarte", "both")
    }
    print({name: f"{run.closure_drift:.3g}" for name, run in runs.items()})
    assert runs["baumgarte"].closure_drift < 0.1 * runs["none"].closure_drift
    assert runs["both"].closure_drift < 1e-12


def test_tabulated_torque_law_is_exact_on_its_grid_and_linear_between(mech):
    """The torque table returns its rows at grid times and interpolates linearly between them."""
    t = np.linspace(0.0, 1.0, 2001)
    tau = np.column_stack([np.sin(t), np.cos(t), t**2])
    law = dynamics.TabulatedTorqueLaw(mech, t, tau)
    q, v = np.zeros(mech.model.nq), np.zeros(mech.model.nv)
    assert np.array_equal(law(t[777], q, v), tau[777])
    mid = 0.5 * (t[10] + t[11])
    assert np.allclose(law(mid, q, v), 0.5 * (tau[10] + tau[11]), rtol=0, atol=1e-15)
    pd = dynamics.TabulatedTorqueLaw(mech, t, tau, tau, 0 * tau, kp=2.0, kd=3.0)
    q_act = [mech.joint_index_q(n) for n in mech.actuated]
    q[q_act], v[mech.actuated_v] = 0.1, 0.2
    assert np.allclose(pd(t[5], q, v), tau[5] + 2.0 * (tau[5] - 0.1) + 3.0 * (0 - 0.2), rtol=0, atol=1e-15)


def test_generic_trajectory_route_from_theta_equals_the_closed_form(mech):
    """From theta(t) alone, the generic layer (warm-started assembly, G from the closure Jacobian) gives the closed form's torques."""
    samples = PeriodicScreening().sample(np.linspace(1.0, 1.2, 21))
    fast = dynamics.driving_torques(mech, samples)
    legs = fast.motion.legs
    generic = closedloop.trajectory_inverse_dynamics(mech, legs.theta, legs.theta_dot, legs.theta_ddot, fast.motion.q[0] + 0.01)
    assert generic.residual < 1e-10
    assert np.abs(generic.q - fast.motion.q).max() < 1e-9  # the same assembly branch, sample after sample
    assert np.abs(generic.tau - fast.tau).max() < 1e-9 * np.abs(fast.tau).max()


def test_closed_form_routes_refuse_another_mechanism_in_one_line(tmp_path):
    """driving_torques, generalized_inertia and computed_torque on a generic mechanism name the generic routes."""
    from rrc_rrs_pin.errors import ParameterError

    from .models.mechanisms import five_bar

    other = closedloop.load_mechanism(*five_bar().write(tmp_path), visuals=False)
    samples = CycloidTrajectory().sample([0.0])
    calls = {
        "driving_torques": lambda: dynamics.driving_torques(other, samples),
        "generalized_inertia": lambda: dynamics.generalized_inertia(other, samples.pose),
        "computed_torque": lambda: dynamics.computed_torque(other, CycloidTrajectory(), 1e-3, duration=0.01),
    }
    for name, call in calls.items():
        with pytest.raises(ParameterError, match=f"{name} is the 2-RRC/1-RRS's closed-form route.*closedloop"):
            call()
