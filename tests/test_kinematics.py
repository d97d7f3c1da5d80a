"""Kinematics: closed-form IK against Pinocchio, FK, and the velocity and acceleration maps."""

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from rrc_rrs_pin import closedloop
from rrc_rrs_pin.rrc_rrs import kinematics
from rrc_rrs_pin.errors import ClosureError, ParameterError, SingularConfigurationError, UnreachablePoseError, WorkingModeError
from rrc_rrs_pin.rrc_rrs.model import rrc_rrs_mechanism
from rrc_rrs_pin.rrc_rrs.parameters import Parameters
from rrc_rrs_pin.rrc_rrs.working_modes import PAPER_MODE, Knee, WorkingMode

from .conftest import random_poses

CLOSURE_TOLERANCE = 1e-12  # [m, rad]: the acceptance bound; IK is exact to rounding
ROUND_TRIP_TOLERANCE = 1e-10  # [m, rad]: FK is Newton to 1e-13 on a well-conditioned map
FD_STEP = 1e-6  # [s]: central differences, error O(h^2) ~ 1e-12 times third derivatives
FD_TOLERANCE = 1e-7  # relative; central-difference truncation plus rounding/h ~ 1e-10
CONSTRAINT_TOLERANCE = 1e-10  # the acceptance bound on J_c v and J_c a + Jdot_c v
MODES = WorkingMode.all()
UNEQUAL = Parameters(b2=0.10, b4=0.13, l11=0.18, l12=0.24, l21=0.21, l22=0.17, l31=0.19, l32=0.23)
"""A geometry with every link length different, so that nothing rests on the paper's symmetries."""


def platform_placement_error(mech, q, pose):
    data = mech.create_data()
    pin.framesForwardKinematics(mech.model, data, q)
    x, z, gamma = pose
    expected = pin.SE3(pin.utils.rotate("x", gamma), np.array([x, 0.0, z]))
    return np.abs(pin.log6(expected.actInv(data.oMf[mech.frame_id("platform")])).vector).max()


@pytest.mark.parametrize("mode", MODES, ids=str)
def test_ik_closes_the_loops_along_the_paper_trajectory(mech, paper_samples, mode):
    """At IK configurations the closure residual is < 1e-12 and the platform frame is at the commanded pose."""
    ik = kinematics.inverse_kinematics(mech, paper_samples.pose, mode)
    data = mech.create_data()
    for q, pose in zip(ik.q, paper_samples.pose):
        assert np.abs(closedloop.closure_residual(mech, data, q)).max() < CLOSURE_TOLERANCE
        assert platform_placement_error(mech, q, pose) < CLOSURE_TOLERANCE


@pytest.mark.parametrize("mode", MODES, ids=str)
def test_ik_closes_the_loops_at_random_poses(mech, rng, mode):
    """Same property at 50 seeded random reachable poses."""
    poses = random_poses(rng, 50)
    ik = kinematics.inverse_kinematics(mech, poses, mode)
    data = mech.create_data()
    for q, pose in zip(ik.q, poses):
        assert np.abs(closedloop.closure_residual(mech, data, q)).max() < CLOSURE_TOLERANCE
        assert platform_placement_error(mech, q, pose) < CLOSURE_TOLERANCE


def test_the_eight_modes_are_distinct_solutions(mech, rng):
    """For one pose the 8 working modes give 8 different theta, each closing the loops."""
    pose = random_poses(rng, 1)[0]
    thetas = np.array([kinematics.solve_legs(mech.params, pose, mode)[0] for mode in MODES])
    distances = np.abs(thetas[:, None, :] - thetas[None, :, :]).max(axis=2)
    assert np.all(distances[~np.eye(8, dtype=bool)] > 1e-3)


def test_paper_mode_matches_the_specs_description(mech, paper_samples):
    """Paper mode: alpha_i in (pi/2, pi), knee C1 on the +X side and C2, C3 on the +Y side of their reach lines."""
    p = mech.params
    theta, alpha = kinematics.solve_legs(p, paper_samples.pose, PAPER_MODE)
    assert np.all((alpha > np.pi / 2) & (alpha < np.pi))
    u, w = kinematics.leg_targets(p, paper_samples.pose)
    l1 = np.array([p.l11, p.l21, p.l31])
    knee_u, knee_w = l1 * np.cos(theta), l1 * np.sin(theta)
    # The knee's side of the reach line: sign of the 2D cross product (target x knee).
    assert np.all(u * knee_w - w * knee_u < 0)


def test_equal_links_swap_theta_and_alpha_between_roots(mech, rng):
    """With l_i1 = l_i2 the other root swaps theta_i and alpha_i (SPEC.md)."""
    pose = random_poses(rng, 1)[0]
    theta_r, alpha_r = kinematics.solve_legs(mech.params, pose, WorkingMode.from_name("RRR"))
    theta_l, alpha_l = kinematics.solve_legs(mech.params, pose, WorkingMode.from_name("LLL"))
    assert np.allclose(theta_r, alpha_l, atol=1e-12) and np.allclose(alpha_r, theta_l, atol=1e-12)


@pytest.mark.parametrize("mode", MODES, ids=str)
def test_fk_of_ik_and_ik_of_fk_round_trip(mech, rng, mode):
    """FK(IK(x)) = x near a guess, and IK(FK(theta)) = theta in the requested mode, to 1e-10."""
    for pose in random_poses(rng, 10):
        ik = kinematics.inverse_kinematics(mech, pose, mode)
        fk = kinematics.forward_kinematics(mech, ik.theta, mode, guess=pose + [0.01, -0.01, 0.05])
        assert np.abs(fk.pose - pose).max() < ROUND_TRIP_TOLERANCE
        assert fk.residual < 1e-12 and fk.mode == mode
        assert np.array_equal(fk.q[ACTUATED_Q(mech)], ik.theta)
        theta_back = kinematics.solve_legs(mech.params, fk.pose, mode)[0]
        assert np.abs(theta_back - ik.theta).max() < ROUND_TRIP_TOLERANCE


def test_fk_round_trips_on_an_unequal_geometry_in_every_mode(rng):
    """With every link length different, FK(IK(x)) = x near a guess and the hips come back, in all 8 modes."""
    mech = rrc_rrs_mechanism(UNEQUAL, visuals=False)
    for pose in np.array([0.02, 0.24, 0.1]) + rng.uniform(-0.02, 0.02, (3, 3)):
        for mode in MODES:
            ik = kinematics.inverse_kinematics(mech, pose, mode)
            fk = kinematics.forward_kinematics(mech, ik.theta, mode, guess=pose + 0.005)
            assert np.abs(fk.pose - pose).max() < ROUND_TRIP_TOLERANCE and fk.residual < 1e-12
            assert knee_modes(mech, fk.q)[0] == mode.name


@pytest.mark.parametrize("mode", MODES, ids=str)
def test_fk_without_guess_returns_the_trajectorys_own_pose(mech, paper_samples, mode):
    """Along the paper's trajectory, FK from the default start returns the commanded pose in every mode."""
    ik = kinematics.inverse_kinematics(mech, paper_samples.pose[::10], mode)
    for theta, pose in zip(ik.theta, paper_samples.pose[::10]):
        assert np.abs(kinematics.forward_kinematics(mech, theta, mode).pose - pose).max() < ROUND_TRIP_TOLERANCE


def ACTUATED_Q(mech):
    return [mech.joint_index_q(name) for name in mech.actuated]


def knee_modes(mech, q):
    """The working mode read off a tree configuration: the sign of sin(knee joint angle) of each leg."""
    knees = [q[mech.joint_index_q(f"leg{i}_knee")] for i in (1, 2, 3)]
    return "".join("R" if np.sin(k) > 0 else "L" for k in knees), min(abs(np.sin(k)) for k in knees)


def newton_assemblies(mech, rng, theta, starts=60):
    """Assemblies of theta found by Pinocchio's closure Newton from random tree configurations.

    An independent route to the closed form's assembly_modes: nothing of the
    leg geometry enters, only the URDF and its closures. Returns the distinct
    (pose, mode name, min |sin knee|) found.
    """
    slides = [mech.joint_index_q(name) for name in ("leg2_slide", "leg3_slide")]
    found = []
    for _ in range(starts):
        q = rng.uniform(-np.pi, np.pi, mech.model.nq)
        q[slides] = rng.uniform(-0.4, 0.4)
        q[ACTUATED_Q(mech)] = theta
        try:
            q = closedloop.project_configuration(mech, q, fixed_v=mech.actuated_v, tol=1e-12, max_iter=30).q
        except ClosureError:
            continue
        pose = kinematics.platform_pose(mech, q)
        if all(pose_distance(mech, pose, other) > 1e-7 for other, *_ in found):
            found.append((pose, *knee_modes(mech, q)))
    return found


def pose_distance(mech, a, b):
    d = np.asarray(a) - np.asarray(b)
    return max(abs(d[0]), abs(d[1]), mech.params.b4 * abs(np.angle(np.exp(1j * d[2]))))


@pytest.mark.parametrize(
    ("theta", "params"),
    [([10.0, 10.0, 10.0], None), ("random", None), ("random", None), ("random", UNEQUAL), ("RLR", UNEQUAL)],
    ids=["10-10-10", "random-1", "random-2", "unequal-random", "unequal-RLR"],
)
def test_assembly_modes_are_all_the_assemblies_pinocchio_finds(mech, rng, theta, params):
    """Every assembly that random-start Newton on the closures reaches is in assembly_modes, in the same mode."""
    mech = mech if params is None else rrc_rrs_mechanism(params, visuals=False)
    if theta == "random":
        theta = rng.uniform(-np.pi, np.pi, 3)
    elif isinstance(theta, str):  # the hips of a pose in that mode: 8 assemblies on the unequal geometry
        theta = kinematics.solve_legs(mech.params, [0.02, 0.24, 0.1], WorkingMode.from_name(theta))[0]
    theta = np.asarray(theta, dtype=float)
    found = kinematics.assembly_modes(mech.params, theta)
    newton = newton_assemblies(mech, rng, theta)
    assert len(newton) >= 2
    for pose, mode_name, sin_knee in newton:
        k = int(np.argmin([pose_distance(mech, pose, p) for p in found.poses]))
        assert pose_distance(mech, pose, found.poses[k]) < 1e-9
        assert found.singular[k] == (sin_knee < kinematics.LEG_SINGULARITY_TOLERANCE)
        if not found.singular[k]:
            assert found.modes[k].name == mode_name
    # Nothing spurious: each closed-form assembly closes the legs' circles exactly.
    p = mech.params
    l1, l2 = np.array([p.l11, p.l21, p.l31]), np.array([p.l12, p.l22, p.l32])
    for pose in found.poses:
        u, w = kinematics.leg_targets(p, pose[None])
        assert np.abs(np.hypot(u[0] - l1 * np.cos(theta), w[0] - l1 * np.sin(theta)) - l2).max() < 1e-12


def test_every_pose_is_among_the_assemblies_of_its_own_theta(mech, rng):
    """In a box wider than the workspace, IK(x) in any mode assembles back into x, in that mode.

    The first pose is one that once was missed: leg 1's seed lay at its tangent
    point, where Newton could not move x_p.
    """
    low, high = np.array([-0.15, 0.05, -0.8]), np.array([0.15, 0.38, 0.8])
    poses = np.vstack([[-0.10050596, 0.09443745, 0.34532874], low + (high - low) * rng.random((60, 3))])
    checked = 0
    for pose in poses:
        for mode in MODES:
            try:
                theta = kinematics.solve_legs(mech.params, pose, mode)[0]
            except (UnreachablePoseError, SingularConfigurationError):
                continue
            found = kinematics.assembly_modes(mech.params, theta)
            k = int(np.argmin([pose_distance(mech, pose, other) for other in found.poses]))
            assert pose_distance(mech, pose, found.poses[k]) < 1e-10, (pose, mode.name)
            assert found.modes[k] == mode and not found.singular[k]
            checked += 1
    assert checked > 200


@pytest.fixture(scope="module")
def newton_10(mech):
    """The assemblies of theta = (10, 10, 10) rad that random-start Newton finds (computed once)."""
    return newton_assemblies(mech, np.random.default_rng(10), np.array([10.0, 10.0, 10.0]))


@pytest.mark.parametrize("mode", MODES, ids=str)
def test_fk_of_10_10_10_returns_the_requested_mode_or_says_which_it_reaches(mech, newton_10, mode):
    """theta = (10, 10, 10) rad: FK gives a pose of the asked mode when Pinocchio finds one, else WorkingModeError."""
    theta = np.array([10.0, 10.0, 10.0])
    newton = newton_10
    regular = {name for _, name, sin_knee in newton if sin_knee > kinematics.LEG_SINGULARITY_TOLERANCE}
    if mode.name in regular:
        fk = kinematics.forward_kinematics(mech, theta, mode)
        assert knee_modes(mech, fk.q)[0] == mode.name and fk.mode == mode
        assert np.array_equal(fk.q[ACTUATED_Q(mech)], theta)
        assert np.abs(np.angle(np.exp(1j * (kinematics.solve_legs(mech.params, fk.pose, mode)[0] - theta)))).max() < 1e-10
        assert np.abs(closedloop.closure_residual(mech, mech.create_data(), fk.q)).max() < 1e-12
    else:
        with pytest.raises(WorkingModeError) as error:
            kinematics.forward_kinematics(mech, theta, mode)
        message = str(error.value)
        assert "theta = (10, 10, 10) rad" in message and f"working mode {mode.name}" in message
        assert ", ".join(sorted(regular)) in message and "\n" not in message
        assert error.value.mode == mode.name and set(error.value.reached) == regular


def test_fk_of_10_10_10_in_the_papers_mode_is_not_on_another_branch(mech):
    """The issue's case: in mode RRR the result's knees all lie on the RRR side (it once returned RLR)."""
    fk = kinematics.forward_kinematics(mech, [10.0, 10.0, 10.0], PAPER_MODE)
    assert knee_modes(mech, fk.q)[0] == "RRR"


def test_fk_where_nothing_assembles_raises_closure_error(rng):
    """Legs 2 and 3 pointing apart, with a narrow platform, cannot meet: ClosureError, and Newton agrees."""
    narrow = rrc_rrs_mechanism(Parameters(b4=0.06), visuals=False)
    theta = np.array([0.5, 0.0, np.pi])  # knees C2, C3 0.64 m apart; 0.2 + 0.12 + 0.2 m at most can close
    assert len(kinematics.assembly_modes(narrow.params, theta).poses) == 0
    assert newton_assemblies(narrow, rng, theta, starts=30) == []
    with pytest.raises(ClosureError, match="assembles in no working mode"):
        kinematics.forward_kinematics(narrow, theta)


def test_fk_rejects_bad_theta_and_generic_mechanisms(mech):
    """Malformed theta, and a mechanism without 2-RRC/1-RRS parameters, give one-line ParameterErrors."""
    with pytest.raises(ParameterError, match="3 finite angles"):
        kinematics.forward_kinematics(mech, [0.1, float("nan"), 0.2])
    with pytest.raises(ParameterError, match="3 finite angles"):
        kinematics.forward_kinematics(mech, [0.1, 0.2])
    with pytest.raises(ParameterError, match="guess must be one pose"):
        kinematics.forward_kinematics(mech, [0.9, 0.7, 0.6], guess=np.zeros((2, 3)))
    with pytest.raises(ParameterError, match="NaN"):
        kinematics.forward_kinematics(mech, [0.9, 0.7, 0.6], guess=[0.0, float("nan"), 0.0])
    with pytest.raises(ParameterError, match="three letters"):
        kinematics.forward_kinematics(mech, [0.9, 0.7, 0.6], "RRX")
    with pytest.raises(ParameterError, match="got 3"):
        kinematics.forward_kinematics(mech, [0.9, 0.7, 0.6], 3)
    by_name = kinematics.forward_kinematics(mech, [0.9, 0.7, 0.6], "rrl")
    assert by_name.mode == WorkingMode.from_name("RRL") == kinematics.forward_kinematics(mech, [0.9, 0.7, 0.6], by_name.mode).mode
    from rrc_rrs_pin.resources import CLOSURES_PATH, URDF_PATH

    generic = closedloop.load_mechanism(URDF_PATH, CLOSURES_PATH, visuals=False)
    with pytest.raises(ParameterError, match="closedloop.assemble"):
        kinematics.forward_kinematics(generic, [0.9, 0.7, 0.6])


def _smooth_motion(rng):
    """A fast random smooth platform motion x(t) and its exact derivatives."""
    centre = np.array([0.0, 0.24, 0.0])
    amp, freq, phase = rng.uniform(0.01, 0.04, 3) * [1, 1, 4], rng.uniform(1, 4, 3), rng.uniform(0, 6, 3)

    def x(t):
        w = 2 * np.pi * freq
        return (centre + amp * np.sin(w * t + phase), amp * w * np.cos(w * t + phase), -amp * w**2 * np.sin(w * t + phase))

    return x


@pytest.mark.parametrize("mode", MODES, ids=str)
def test_rate_and_acceleration_maps_match_finite_differences(mech, rng, mode):
    """Analytic theta_dot, v, theta_ddot, a equal central differences of the closed-form IK."""
    motion = _smooth_motion(rng)
    h = FD_STEP
    for t in rng.uniform(0, 1, 5):
        x, xd, xdd = motion(t)
        tm = kinematics.tree_motion(mech, x, xd, xdd, mode)
        q_minus, q0, q_plus = (kinematics.inverse_kinematics(mech, motion(t + s)[0], mode).q for s in (-h, 0.0, h))
        v_fd = (q_plus - q_minus) / (2 * h)
        a_fd = (q_plus - 2 * q0 + q_minus) / h**2
        scale_v, scale_a = max(1.0, np.abs(v_fd).max()), max(1.0, np.abs(a_fd).max())
        assert np.abs(tm.v[0] - v_fd).max() < FD_TOLERANCE * scale_v
        # The second difference loses more digits: rounding/h^2 ~ 1e-4.
        assert np.abs(tm.a[0] - a_fd).max() < 1e-3 * scale_a
        theta_idx = [mech.joint_index_v(n) for n in mech.actuated]
        assert np.allclose(tm.legs.theta_dot[0], tm.v[0][theta_idx])


@pytest.mark.parametrize("mode", MODES, ids=str)
def test_acceleration_map_matches_differences_of_the_rate_map(mech, rng, mode):
    """theta_ddot equals a central difference of the analytic theta_dot (a sharper check than 2nd differences)."""
    motion = _smooth_motion(rng)
    h = FD_STEP
    for t in rng.uniform(0, 1, 5):
        legs = kinematics.leg_motion(mech.params, *motion(t), mode)
        plus = kinematics.leg_motion(mech.params, *motion(t + h), mode)
        minus = kinematics.leg_motion(mech.params, *motion(t - h), mode)
        for rate, acc, p, m in (("theta_dot", "theta_ddot", plus, minus), ("alpha_dot", "alpha_ddot", plus, minus)):
            fd = (getattr(p, rate) - getattr(m, rate)) / (2 * h)
            assert np.abs(getattr(legs, acc) - fd).max() < FD_TOLERANCE * max(1.0, np.abs(fd).max())


@pytest.mark.parametrize("mode", MODES, ids=str)
def test_tree_motion_satisfies_the_closure_rates(mech, rng, mode):
    """J_c v = 0 and J_c a + Jdot_c v = 0 to 1e-10 at fast random states."""
    motion = _smooth_motion(rng)
    data = mech.create_data()
    for t in rng.uniform(0, 1, 5):
        tm = kinematics.tree_motion(mech, *motion(t), mode)
        q, v, a = tm.q[0], tm.v[0], tm.a[0]
        J = closedloop.closure_jacobian(mech, data, q)
        assert np.abs(J @ v).max() < CONSTRAINT_TOLERANCE
        assert np.abs(J @ a + closedloop.closure_drift(mech, data, q, v)).max() < CONSTRAINT_TOLERANCE


def test_closure_jacobian_annihilates_finite_difference_velocities(mech, rng):
    """Pinocchio's RigidConstraintModel Jacobian and ours both annihilate an FD velocity of the IK."""
    motion = _smooth_motion(rng)
    h = FD_STEP
    data, cdatas = mech.create_data(), mech.create_constraint_datas()
    for t in rng.uniform(0, 1, 3):
        q = kinematics.inverse_kinematics(mech, motion(t)[0]).q
        v_fd = (kinematics.inverse_kinematics(mech, motion(t + h)[0]).q - kinematics.inverse_kinematics(mech, motion(t - h)[0]).q) / (2 * h)
        assert np.abs(closedloop.closure_jacobian(mech, data, q) @ v_fd).max() < 1e-8
        pin.computeJointJacobians(mech.model, data, q)
        for cm, cd in zip(mech.constraint_models, cdatas):
            cm.calc(mech.model, data, cd)
        J_pin = pin.getConstraintsJacobian(mech.model, data, mech.constraint_models, cdatas)
        assert np.abs(J_pin @ v_fd).max() < 1e-8
        assert closedloop.numerical_rank(J_pin) == 7


def test_closure_rank_is_seven_along_the_trajectory(mech, paper_samples):
    """The 9 closure rows have rank 7 at every sample, so the mechanism has 10 - 7 = 3 DOF."""
    ik = kinematics.inverse_kinematics(mech, paper_samples.pose)
    data = mech.create_data()
    ranks = {closedloop.numerical_rank(closedloop.closure_jacobian(mech, data, q)) for q in ik.q}
    assert ranks == {7}


@pytest.mark.parametrize("mode", MODES, ids=str)
def test_closed_form_velocity_basis_spans_the_closure_null_space(mech, rng, mode):
    """Analytic G has J_c G = 0, S G = I and equals the numerical basis from J_c."""
    data = mech.create_data()
    poses = random_poses(rng, 5)
    G = kinematics.closed_form_velocity_basis(mech, poses, mode)
    for pose, Gk in zip(poses, G):
        q = kinematics.inverse_kinematics(mech, pose, mode).q
        J = closedloop.closure_jacobian(mech, data, q)
        assert np.abs(J @ Gk).max() < CONSTRAINT_TOLERANCE
        assert np.abs(mech.selection @ Gk - np.eye(3)).max() < 1e-14
        assert np.abs(Gk - closedloop.velocity_basis(mech, J)).max() < 1e-10


def test_forward_rate_and_acceleration_maps_invert_the_inverse_maps(mech, rng):
    """platform_rates(theta_dot(x_dot)) = x_dot and platform_accelerations(theta_ddot) = x_ddot."""
    motion = _smooth_motion(rng)
    for t in rng.uniform(0, 1, 5):
        x, xd, xdd = motion(t)
        legs = kinematics.leg_motion(mech.params, x, xd, xdd)
        assert np.abs(kinematics.platform_rates(mech.params, x, legs.theta_dot) - xd).max() < 1e-12
        assert np.abs(kinematics.platform_accelerations(mech.params, x, xd, legs.theta_ddot) - xdd).max() < 1e-10


def test_vectorised_maps_equal_per_sample_calls(mech, paper_samples):
    """The (N, 3) forms give the same numbers as N single calls."""
    s = paper_samples
    tm = kinematics.tree_motion(mech, s.pose, s.pose_dot, s.pose_ddot)
    for k in (0, 77, 200):
        single = kinematics.tree_motion(mech, s.pose[k], s.pose_dot[k], s.pose_ddot[k])
        assert np.array_equal(single.q[0], tm.q[k]) and np.allclose(single.a[0], tm.a[k], rtol=0, atol=1e-15)


@pytest.mark.parametrize("mode", [PAPER_MODE, WorkingMode.from_name("LRL")], ids=str)
def test_motion_of_samples_is_solved_once_and_slices_like_its_samples(mech, paper_samples, mode):
    """kinematics.motion keeps pose, mode and t; a slice of it equals the motion of the sliced samples."""
    s = paper_samples
    whole = kinematics.motion(mech, s, mode)
    assert len(whole) == len(s.t) and whole.mode == mode
    assert np.array_equal(whole.pose, s.pose) and np.array_equal(whole.t, s.t)
    assert np.array_equal(whole.theta, kinematics.inverse_kinematics(mech, s.pose, mode).theta)
    for index in (slice(40, 90), np.array([3, 150, 7]), 123):
        part = whole[index]
        alone = kinematics.tree_motion(mech, s.pose[index], s.pose_dot[index], s.pose_ddot[index], mode)
        for name in ("q", "v", "a", "G", "theta", "theta_dot", "theta_ddot"):
            assert np.allclose(getattr(part, name), getattr(alone, name), rtol=0, atol=1e-12), name
        assert np.array_equal(part.t, np.atleast_1d(s.t[index])) and part.q.ndim == 2


def test_motion_names_the_time_of_an_unreachable_sample(mech, paper_samples):
    """A trajectory sample out of reach raises UnreachablePoseError carrying its time and index."""
    s = paper_samples
    pose = s.pose.copy()
    pose[17] = [0.05, 0.45, 0.1]
    with pytest.raises(UnreachablePoseError) as error:
        kinematics.motion(mech, dataclasses.replace(s, pose=pose), PAPER_MODE)
    assert error.value.index == 17 and error.value.time == s.t[17]
    assert f"at t = {s.t[17]:.4g} s: leg" in str(error.value)


def test_unreachable_pose_names_leg_pose_and_excess(mech):
    """A pose out of reach raises UnreachablePoseError naming the leg, the pose and how far out it is."""
    with pytest.raises(UnreachablePoseError) as error:
        kinematics.inverse_kinematics(mech, [0.05, 0.45, 0.1])
    e = error.value
    assert e.leg in (1, 2, 3) and e.excess > 0 and e.pose == (0.05, 0.45, 0.1)
    message = str(e)
    assert f"leg {e.leg} cannot reach" in message and "0.45" in message and "at most 0.4 m" in message


def test_stretched_leg_is_singular(mech):
    """A pose that stretches leg 1 exactly raises SingularConfigurationError."""
    p = mech.params
    z = np.sqrt((p.l11 + p.l12) ** 2 - (0.0 + p.b3 - p.b1) ** 2)
    with pytest.raises(SingularConfigurationError, match="leg 1 is stretched"):
        kinematics.inverse_kinematics(mech, [0.0, z, 0.0])


def test_direct_singularity_is_reported(mech):
    """Where link C1P1 is vertical (cos alpha1 = 0) leg 1 cannot push along X: the forward map is singular."""
    p = mech.params
    # Choose theta1, alpha1 = pi/2 and read the pose off Eq. 10.
    theta1 = 0.6
    x = p.l11 * np.cos(theta1) + p.b1 - p.b3
    z = p.l11 * np.sin(theta1) + p.l12
    with pytest.raises(SingularConfigurationError, match="direct-kinematics singularity"):
        kinematics.pose_jacobian(p, [x, z, 0.0], PAPER_MODE)


def test_working_mode_names_parse():
    """Mode names are three letters R/L; anything else is a ParameterError."""
    assert WorkingMode.from_name("rrl") == WorkingMode(Knee.RIGHT, Knee.RIGHT, Knee.LEFT)
    assert len(set(MODES)) == 8 and MODES[0] == PAPER_MODE
    with pytest.raises(ParameterError, match="three letters"):
        WorkingMode.from_name("RRX")
