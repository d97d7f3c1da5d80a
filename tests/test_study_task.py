"""Generic task kinematics, maps and task-space motions (closedloop._task, _workspace, _trajectory) on the five-bar
and the delta templates, checked against closed forms and independent routes."""

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from scipy.optimize import brentq

from rrc_rrs_pin import closedloop
from rrc_rrs_pin.closedloop._task import Task, TaskKinematics
from rrc_rrs_pin.closedloop._template import load_template
from rrc_rrs_pin.closedloop._trajectory import Cycloid, task_motion
from rrc_rrs_pin.closedloop._workspace import (
    DIRECT_SINGULAR, INVERSE_SINGULAR, REGULAR, UNREACHABLE, Branch, TaskMapper, grid_axes, motion_margin, task_map,
)  # fmt: skip

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
L1, L2, HALF = 0.25, 0.35, 0.15  # the five-bar template's defaults [m]
A, B = np.array([-HALF, 0.0]), np.array([HALF, 0.0])  # the motors (x, z) [m]

IK_TOLERANCE = 1e-10
"""The end frame's distance to its target after assembly (the solver's own bound is 1e-11) [m]."""


@pytest.fixture(scope="module")
def five_bar():
    template = load_template(EXAMPLES / "five_bar" / "five_bar.template.toml")
    mech = template.load()
    task = Task("left_tip", ("x", "z"), length=0.3)
    kin = TaskKinematics(mech, task)
    guess = pin.neutral(mech.model)
    branch = Branch("out", template.modes["out"])
    guess[branch.bind(mech)[0]] = branch.bind(mech)[1]
    home = kin.solve([0.0, 0.4], guess).q
    return mech, task, kin, home, branch


def _legs(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return np.linalg.norm(p - A, axis=-1), np.linalg.norm(p - B, axis=-1)


def test_five_bar_map_reachability_is_the_closed_form_two_link_reach(five_bar):
    """Cell for cell, the generic map reaches a tip pose iff both two-link legs do: |l1 - l2| <= |p - motor| <= l1 + l2."""
    mech, task, _, home, branch = five_bar
    axes = grid_axes([[-0.613, 0.587], [-0.217, 0.683]], [25, 19])  # off the round numbers: no pose on a reach circle
    m = task_map(TaskMapper(mech, task, home, branch), axes, 0.05)
    rA, rB = _legs(m.points)
    reach = (abs(L1 - L2) <= rA) & (rA <= L1 + L2) & (abs(L1 - L2) <= rB) & (rB <= L1 + L2)
    assert reach.sum() > 150 and (~reach).sum() > 150
    np.testing.assert_array_equal(m.klass != UNREACHABLE, reach)
    # Every inverse-singular cell lies next to a reach circle; every regular one keeps kappa >= the tolerance.
    inverse = m.klass == INVERSE_SINGULAR
    gap = np.minimum.reduce([abs(rA - (L1 + L2)), abs(rA - abs(L1 - L2)), abs(rB - (L1 + L2)), abs(rB - abs(L1 - L2))])
    assert inverse.any() and gap[inverse].max() < 0.05
    assert np.all(m.conditioning[m.klass == REGULAR] >= 0.05)


def test_inverse_kinematics_by_assembly_reaches_the_pose(five_bar):
    """x(q) equals the target, the closures hold, and the elbows keep the mode's signs."""
    mech, _, kin, home, branch = five_bar
    rng = np.random.default_rng(3)
    q = home
    for target in np.array([0.0, 0.4]) + rng.uniform(-0.12, 0.12, size=(10, 2)):
        q = kin.solve(target, q).q
        assert np.abs(kin.coordinates(q) - target).max() < IK_TOLERANCE
        assert np.linalg.norm(closedloop.closure_residual(mech, mech.create_data(), q)) < IK_TOLERANCE
        assert TaskMapper(mech, kin.task, home, branch).on_branch(q)


def test_indices_vanish_at_the_closed_form_singularities(five_bar):
    """kappa -> 0 with a stretched left leg (named inverse) and with the distal links in line (named direct)."""
    mech, task, kin, home, branch = five_bar
    mapper = TaskMapper(mech, task, home, branch)
    direction = np.array([np.cos(1.2), np.sin(1.2)])
    q = home
    for fraction in (0.99, 0.9999, 1.0):
        q = kin.solve(A + fraction * (L1 + L2) * direction, q).q
    stretched = kin.indices(q)
    assert stretched.conditioning < 1e-4 and stretched.kind(mapper.reference) == "inverse"
    # The direct singularity: elbows 2 l2 apart, the tip midway (closed form).
    elbow_left = A + L1 * np.array([np.cos(np.radians(120)), np.sin(np.radians(120))])
    angle = brentq(lambda a: np.linalg.norm(B + L1 * np.array([np.cos(a), np.sin(a)]) - elbow_left) - 2 * L2, 0.0, 1.5)
    tip = 0.5 * (elbow_left + B + L1 * np.array([np.cos(angle), np.sin(angle)]))
    for offset, bound in ((0.002, 1e-2), (0.0, 1e-6)):
        ind = kin.indices(kin.solve(tip + [0.0, offset], home).q)
        assert ind.conditioning < bound and ind.kind(mapper.reference) == "direct"
    assert kin.indices(home).conditioning > 0.5


def test_crossing_a_direct_singularity_between_samples_is_found_and_named(five_bar):
    """A path through the in-line distal links has least margin 0 (not a sampled positive value), named direct,
    located where the closed-form cross product of the two distal links changes sign."""
    mech, task, kin, home, branch = five_bar
    mapper = TaskMapper(mech, task, home, branch)
    elbow_left = A + L1 * np.array([np.cos(np.radians(120)), np.sin(np.radians(120))])
    angle = brentq(lambda a: np.linalg.norm(B + L1 * np.array([np.cos(a), np.sin(a)]) - elbow_left) - 2 * L2, 0.0, 1.5)
    tip = 0.5 * (elbow_left + B + L1 * np.array([np.cos(angle), np.sin(angle)]))
    path = Cycloid(tip - [0.0, 0.03], tip + [0.0, 0.05], 1.0)
    t = path.times(12)
    result = motion_margin(mapper, path, t, home)
    assert result.crossing is not None and result.crossing["kind"] == "direct"
    assert result.least == 0.0 and np.min(result.margin) > 0.0

    def cross(time):  # the closed form: elbows by two-link IK in mode "out", then the distal links' cross product
        p = path(np.array([time]))[0]
        elbows = []
        for motor, sign in ((A, 1.0), (B, -1.0)):
            d = p - motor
            r = np.linalg.norm(d)
            along = (L1**2 - L2**2 + r**2) / (2 * r)
            normal = np.array([-d[1], d[0]]) / r
            elbows.append(motor + along * d / r + sign * np.sqrt(L1**2 - along**2) * normal)
        u, w = p - elbows[0], p - elbows[1]
        return u[0] * w[1] - u[1] * w[0]

    closed_form = brentq(cross, *result.crossing["between"], xtol=1e-12)
    assert result.crossing["time"] == pytest.approx(closed_form, abs=1e-7)


def test_task_motion_torques_equal_the_joint_space_route(five_bar):
    """Torques along a task cycloid equal those of trajectory_inverse_dynamics on the same actuator motion,
    and the end frame follows the path with the cycloid's rates (central differences)."""
    mech, task, kin, home, _ = five_bar
    path = Cycloid([-0.1, 0.35], [0.1, 0.45], 1.0)
    t = path.times(41)
    motion = task_motion(kin, path, t, home)
    inverse = closedloop.inverse_dynamics(mech, motion.q, motion.v, motion.a)
    joint = closedloop.trajectory_inverse_dynamics(mech, motion.theta, motion.theta_dot, motion.a[:, mech.actuated_v], motion.q[0])
    np.testing.assert_allclose(inverse.tau, joint.tau, rtol=0, atol=1e-8)
    x = np.array([kin.coordinates(q) for q in motion.q])
    np.testing.assert_allclose(x, path(t), rtol=0, atol=IK_TOLERANCE)
    h = 1e-6
    k = 17
    ahead, behind = (kin.solve(path(np.array([t[k] + s]))[0], motion.q[k]).q for s in (h, -h))
    v_fd = pin.difference(mech.model, behind, ahead) / (2 * h)
    np.testing.assert_allclose(v_fd[mech.actuated_v], motion.theta_dot[k], rtol=0, atol=1e-6)


def test_delta_map_and_motion():
    """The delta's platform (x, y, z): the neutral pose is regular and a cycloid stays on the closures with finite torques."""
    template = load_template(EXAMPLES / "delta" / "delta.template.toml")
    mech = template.load()
    kin = TaskKinematics(mech, Task("platform_centre", ("x", "y", "z"), length=0.2))
    neutral = pin.neutral(mech.model)
    home = kin.solve(kin.coordinates(neutral), neutral).q
    kin.check_controlled(home)
    assert kin.indices(home).conditioning > 0.5
    x0 = kin.coordinates(home)
    motion = task_motion(kin, Cycloid(x0 - [0.03, 0.02, 0.03], x0 + [0.03, 0.02, 0.0], 0.5), np.linspace(0, 0.5, 11), home)
    tau = closedloop.inverse_dynamics(mech, motion.q, motion.v, motion.a).tau
    assert tau.shape == (11, 3) and np.all(np.isfinite(tau))


def test_bad_tasks_are_one_line(five_bar):
    """A frame not in the model, an unknown coordinate, and coordinates the actuators do not control are refused."""
    mech, _, _, home, _ = five_bar
    with pytest.raises(closedloop.ParameterError, match=r"unknown frame 'left_tipp'; did you mean 'left_tip'"):
        TaskKinematics(mech, Task("left_tipp", ("x", "z")))
    with pytest.raises(closedloop.ParameterError, match=r"unknown coordinate 'w'"):
        Task("left_tip", ("x", "w"))
    with pytest.raises(closedloop.ParameterError, match=r"do not control coordinate\(s\) y of frame 'left_tip'"):
        TaskKinematics(mech, Task("left_tip", ("x", "y"))).check_controlled(home)
    with pytest.raises(closedloop.ParameterError, match=r"a task of 3 coordinates .* needs as many actuators; the mechanism has 2"):
        TaskKinematics(mech, Task("left_tip", ("x", "y", "z"))).check_controlled(home)


def test_rrc_rrs_generic_map_equals_the_closed_form_in_all_8_modes():
    """On the paper's 2-RRC/1-RRS, the generic map (task: the platform's x, z and rotation about X; a mode's knees
    as its branch) has the closed form's classes cell for cell in all 8 working modes, over a grid that spans the
    legs' whole vertical reach (z from 0.437 m below the base plane, where the closed form reaches nothing, to 0.463 m).

    Near the base plane a leg's wrist passes within 2 mm of its hip axis (equal links, nearly folded), so between
    neighbouring cells its hip turns by up to 2.9 rad: the flood follows it only because a capped Gauss-Newton
    step is never taken for a stall (STALL) and a neighbour's solve that converges off the branch spends none
    of the pose's tries, so that a neighbour whose solve stays on it still gets one.
    """
    import logging

    from rrc_rrs_pin.rrc_rrs.kinematics import inverse_kinematics
    from rrc_rrs_pin.rrc_rrs.model import rrc_rrs_mechanism
    from rrc_rrs_pin.rrc_rrs.parameters import Parameters
    from rrc_rrs_pin.rrc_rrs.working_modes import WorkingMode
    from rrc_rrs_pin.study._workspace import DIRECT_SINGULAR as CF_DIRECT, INVERSE_SINGULAR as CF_INVERSE, REACHABLE, classify

    logging.getLogger("rrc_rrs_pin.rrc_rrs.model").setLevel(logging.ERROR)  # the paper's known inertia note
    params = Parameters()
    mech = rrc_rrs_mechanism(params)
    task = Task("platform", ("x", "z", "rx"), length=params.b4)
    axes = grid_axes([[-0.243, 0.257], [-0.437, 0.463], [-0.61, 0.59]], [9, 17, 4])
    tolerance = 1e-6  # below every grid pose's margin: the classes are reachability and the mode
    for mode in WorkingMode.all():
        home = inverse_kinematics(mech, np.array([0.0, 0.24, 0.0]), mode).q
        knees = {f"leg{i}_knee": float(home[mech.joint_index_q(f"leg{i}_knee")]) for i in (1, 2, 3)}
        generic = task_map(TaskMapper(mech, task, home, Branch(mode.name, knees)), axes, tolerance)
        closed, _, _ = classify(params, generic.points, mode, tolerance)
        expected = np.select([closed == REACHABLE, closed == CF_INVERSE, closed == CF_DIRECT], [REGULAR, INVERSE_SINGULAR, DIRECT_SINGULAR], UNREACHABLE)
        assert (expected == REGULAR).sum() > 150 and (expected == UNREACHABLE).sum() > 50
        low = generic.points[:, 1] < 0.063  # the part of the grid the flood used to lose
        assert (expected[low] == REGULAR).sum() > 100 and (expected[generic.points[:, 1] < -0.4] == UNREACHABLE).all()
        np.testing.assert_array_equal(generic.klass, expected, err_msg=f"mode {mode.name}")


def _one_by_one_flood(mapper, axes, tolerance, max_attempts=2):
    """The map's flood as a plain FIFO queue, one pose solve at a time: the reference of task_map's generations."""
    import collections

    from rrc_rrs_pin.closedloop._workspace import _spacing, classify_pose, grid_poses

    shape = tuple(len(a) for a in axes)
    points = grid_poses(axes)
    klass, conditioning = np.full(len(points), UNREACHABLE), np.full(len(points), np.nan)
    attempts = np.zeros(len(points), dtype=int)
    start = int(np.argmin(np.sum(((points - mapper.kin.coordinates(mapper.home)) / _spacing(axes)) ** 2, axis=1)))
    queue = collections.deque([(start, mapper.home)])
    while queue:
        k, warm = queue.popleft()
        if klass[k] != UNREACHABLE or attempts[k] >= max_attempts:
            continue
        try:
            q = mapper.kin.solve(points[k], warm).q
        except closedloop.ClosureError:
            attempts[k] += 1
            continue
        if not mapper.on_branch(q):
            continue
        ind = mapper.kin.indices(q)
        klass[k], conditioning[k] = classify_pose(ind, tolerance, mapper.reference), ind.conditioning
        for axis in range(len(shape)):
            for step in (-1, 1):
                cell = list(np.unravel_index(k, shape))
                cell[axis] += step
                if 0 <= cell[axis] < shape[axis]:
                    queue.append((int(np.ravel_multi_index(cell, shape)), q))
    return klass, conditioning


FLOOD_CONDITIONING = 1e-12
"""kappa of one pose by the stacked and the one-by-one routes: the same solves, rounding only [-]."""


def test_map_generations_equal_the_one_by_one_flood(five_bar):
    """task_map solves each generation of the flood at once; its classes and kappa equal a one-by-one FIFO flood's
    (per-pose solve and indices) on the five-bar in its mode and on the delta, and solve_many equals solve pose by pose."""
    mech, task, kin, home, branch = five_bar
    delta = load_template(EXAMPLES / "delta" / "delta.template.toml").load()
    delta_kin = TaskKinematics(delta, Task("platform_centre", ("x", "y", "z"), length=0.2))
    neutral = pin.neutral(delta.model)
    delta_home = delta_kin.solve([0.0, 0.0, -0.3], neutral).q
    cases = [
        (TaskMapper(mech, task, home, branch), grid_axes([[-0.6, 0.6], [-0.2, 0.7]], [13, 10]), 0.2),
        (TaskMapper(delta, delta_kin.task, delta_home), grid_axes([[-0.3, 0.3], [-0.3, 0.3], [-0.55, -0.1]], [7, 7, 6]), 0.2),
    ]
    for mapper, axes, tolerance in cases:
        m = task_map(mapper, axes, tolerance)
        klass, conditioning = _one_by_one_flood(mapper, axes, tolerance)
        assert (klass == REGULAR).sum() > 10 and (klass == UNREACHABLE).sum() > 10
        np.testing.assert_array_equal(m.klass, klass)
        np.testing.assert_allclose(m.conditioning, conditioning, rtol=0, atol=FLOOD_CONDITIONING)
    rng = np.random.default_rng(15)
    x = kin.coordinates(home) + rng.uniform(-0.08, 0.08, size=(12, 2))
    x[-1] = [2.0, 2.0]  # out of reach
    many = kin.solve_many(x, np.repeat(home[None], len(x), axis=0))
    assert many[-1] is None
    for xk, pose in zip(x[:-1], many[:-1]):
        one = kin.solve(xk, home)
        np.testing.assert_array_equal(pose.q, one.q)
        assert pose.iterations == one.iterations


DELTA_GRID = ([[-0.3, 0.3], [-0.3, 0.3], [-0.55, -0.1]], [9, 9, 7])
"""The delta study's workspace grid (rrc_rrs_pin/configs/studies/delta.toml)."""


def _platform_tilt(mech, frame: str, Q: np.ndarray) -> np.ndarray:
    """The angle of the frame's rotation away from the world's at each assembly, by Pinocchio's forward kinematics [rad]."""
    model, data, fid = mech.model, mech.model.createData(), mech.model.getFrameId(frame)
    tilts = []
    for q in Q:
        pin.framesForwardKinematics(model, data, q)
        tilts.append(np.linalg.norm(pin.log3(data.oMf[fid].rotation)))
    return np.array(tilts)


def test_held_rotations_keep_the_delta_map_on_its_level_platform_branch():
    """The six rods also close on tilted platforms; with the platform's rotations held, every assembly the map
    finds has the platform level (to 1e-9 rad, its closures and task met), where without them the flood lands
    on a platform tilted by tens of degrees."""
    mech = load_template(EXAMPLES / "delta" / "delta.template.toml").load()
    neutral = pin.neutral(mech.model)
    axes = grid_axes(*DELTA_GRID)
    tilts = {}
    for held in ({}, {"rx": 0.0, "ry": 0.0, "rz": 0.0}):
        kin = TaskKinematics(mech, Task("platform_centre", ("x", "y", "z"), length=0.2, held=held))
        home = kin.solve([0.0, 0.0, -0.3], neutral).q
        kin.check_held(home)
        m = task_map(TaskMapper(mech, kin.task, home), axes, 0.2)
        reached = m.klass != UNREACHABLE
        assert reached.sum() > 250
        tilts[bool(held)] = _platform_tilt(mech, "platform_centre", m.q[reached])
        for q, x in zip(m.q[reached], m.points[reached]):
            assert np.linalg.norm(closedloop.closure_residual(mech, mech.create_data(), q)) < IK_TOLERANCE
            assert np.abs(kin.coordinates(q) - x).max() < IK_TOLERANCE
    assert tilts[True].max() < 1e-9
    assert tilts[False].max() > np.radians(10)


def test_a_held_coordinate_must_be_one_the_mechanism_keeps(five_bar):
    """The five-bar's tip keeps y (planar linkage): holding it is accepted. Its rotation turns with the motors: holding
    it is refused, naming it; a held coordinate that is also a task one, or not a coordinate, is refused."""
    mech, _, kin, home, _ = five_bar
    pin.framesForwardKinematics(mech.model, kin.data, home)
    oMf = kin.data.oMf[kin.frame]
    y, ry = float(oMf.translation[1]), float(pin.log3(oMf.rotation)[1])
    TaskKinematics(mech, Task("left_tip", ("x", "z"), held={"y": y})).check_held(home)
    with pytest.raises(closedloop.ParameterError, match=r"the actuators move the held coordinate\(s\) ry \(\d"):
        TaskKinematics(mech, Task("left_tip", ("x", "z"), held={"ry": ry})).check_held(home)
    with pytest.raises(closedloop.ParameterError, match=r"x cannot be both a task coordinate and held"):
        Task("left_tip", ("x", "z"), held={"x": 0.0})
    with pytest.raises(closedloop.ParameterError, match=r"unknown coordinate 'rw'"):
        Task("left_tip", ("x", "z"), held={"rw": 0.0})


def test_a_map_whose_nearest_pose_is_out_of_reach_seeds_from_the_next(five_bar):
    """The grid pose nearest home (x = 0, z = 0.62: 0.638 m from the left motor, past l1 + l2 = 0.6) is out of
    reach; the flood seeds from the next nearest, and its map holds exactly the closed-form reachable poses of
    the row it can reach, where it was empty before."""
    mech, task, _, home, branch = five_bar
    axes = [np.linspace(-0.06, 0.06, 5), np.array([0.17, 0.62])]
    m = task_map(TaskMapper(mech, task, home, branch), axes, 0.05)
    rA, rB = _legs(m.points)
    reach = (abs(L1 - L2) <= rA) & (rA <= L1 + L2) & (abs(L1 - L2) <= rB) & (rB <= L1 + L2)
    nearest = np.argmin(np.sum(((m.points - [0.0, 0.4]) / [0.03, 0.45]) ** 2, axis=1))
    assert not reach[nearest] and reach.sum() == 5
    np.testing.assert_array_equal(m.klass != UNREACHABLE, reach)


def _delta_reach(points: np.ndarray, R=0.20, La=0.20, Lr=0.45, r=0.05) -> np.ndarray:
    """The closed-form reach of the delta template's defaults, level platform at ``points`` (N, 3): arm i (length La,
    turning in the plane of u_i and z about its base R u_i) meets its rod (length Lr, from the platform at p + r u_i)
    iff |Lr^2 - |d|^2 - La^2| <= 2 La |(d.u_i, d.z)|, with d = p + (r - R) u_i."""
    worst = np.zeros(len(points))
    for k in range(3):
        angle = 2 * np.pi * k / 3
        u, t = np.array([np.cos(angle), np.sin(angle), 0.0]), np.array([-np.sin(angle), np.cos(angle), 0.0])
        d = points + (r - R) * u
        a, b, c = d @ u, d @ t, d[:, 2]
        worst = np.maximum(worst, np.abs(Lr**2 - a * a - b * b - c * c - La**2) / (2 * La * np.hypot(a, c)))
    return worst <= 1.0


def test_delta_map_reachability_is_the_closed_form_parallelogram_reach():
    """Cell for cell over the delta study's grid, the generic map with the platform's rotations held reaches a pose
    iff the closed form does (321 of 567). Without the held rotations one more cell is 'reached', by a tilted
    platform that no parallelogram delta takes."""
    mech = load_template(EXAMPLES / "delta" / "delta.template.toml").load()
    axes = grid_axes(*DELTA_GRID)
    reached = {}
    for held in ({}, {"rx": 0.0, "ry": 0.0, "rz": 0.0}):
        kin = TaskKinematics(mech, Task("platform_centre", ("x", "y", "z"), length=0.2, held=held))
        home = kin.solve([0.0, 0.0, -0.3], pin.neutral(mech.model)).q
        m = task_map(TaskMapper(mech, kin.task, home), axes, 0.2)
        reached[bool(held)] = m.klass != UNREACHABLE
    reach = _delta_reach(m.points)
    assert reach.sum() > 300 and (~reach).sum() > 200
    np.testing.assert_array_equal(reached[True], reach)
    assert (reached[False] & ~reach).sum() >= 1


def test_stacked_gains_equal_the_pose_by_pose_indices(five_bar):
    """indices_many(gains=True), one pseudo-inverse for all poses, gives each pose's |H|, |G| and kappa as indices()
    does (with lstsq), near the stretched leg and the in-line distal links as well as at regular poses."""
    mech, task, kin, home, branch = five_bar
    direction = np.array([np.cos(1.2), np.sin(1.2)])
    q, poses = home, []
    for fraction in (0.6, 0.9, 0.99, 0.9999):
        q = kin.solve(A + fraction * (L1 + L2) * direction, q).q
        poses.append(kin.solve_many(kin.coordinates(q)[None], q[None])[0])
    rng = np.random.default_rng(4)
    poses += [p for p in kin.solve_many(kin.coordinates(home) + rng.uniform(-0.1, 0.1, size=(6, 2)), np.repeat(home[None], 6, 0)) if p]
    stacked = kin.indices_many(np.array([p.jacobian for p in poses]), gains=True)
    for p, s in zip(poses, stacked):
        one = kin.indices(p.q, jacobian=p.jacobian)
        np.testing.assert_allclose([s.conditioning, s.inverse_gain, s.direct_gain], [one.conditioning, one.inverse_gain, one.direct_gain],
                                   rtol=1e-9)  # fmt: skip
        assert s.orientation == one.orientation
    assert max(s.inverse_gain for s in stacked) > 1e2  # the stretched leg's
