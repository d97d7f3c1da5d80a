"""Partial closures (hinge, cylinder, planar, distance): exact rows, and the same physics as the classical cuts.

The independent routes: the same mechanism cut at a hinge, at a weld with the
revolute in the tree, or at a point (tests/models/partial.py) goes through
different closure code and different tree coordinates, and must give the
same accelerations and the same motion; the delta with distance rods must
agree with the ball-jointed delta whose rods are massless.
"""

import numpy as np
import pinocchio as pin
import pytest

from rrc_rrs_pin import closedloop
from rrc_rrs_pin.closedloop import ClosureSpec, ParameterError
from rrc_rrs_pin.closedloop._spec import DEFAULT_AXIS

from .models import partial
from .test_closedloop_closures import FD_TOLERANCE, OFFSETS, _derivative, _off_closures

DYNAMICS_TOLERANCE = 1e-10
"""Agreement of the common joints' accelerations between two cuts of one mechanism, relative to the largest
(at least 1 rad/s^2) [-]. Absolute on the four-bar; on the RSSR (56 rad/s^2) the rod's spin inertia,
5e-6 kg m^2 against 1e-2 for the rest, puts any solve's rounding floor near 1e-10 absolute (measured:
8e-13 on the crank, 1.5e-10 on the rod's ball joint)."""

ROUND_TRIP_TOLERANCE = 1e-9
"""Exact FD(ID(a)) = a, relative to |a| [-]: the project's bound is 1e-6 (test_closedloop_mechanisms); measured
1e-13 on the four-bar and 1.1e-10 on the RSSR's hinge cut, whose rod spins with 5e-6 kg m^2."""

MOTION_TOLERANCE = 1e-8
"""Agreement of the common joints' angles over 1 s of passive motion [rad] (issue 17's acceptance)."""

MOTION_RTOL, MOTION_ATOL = 1e-9, 1e-10
"""Dormand-Prince tolerances of those runs: measured 1.1e-9 rad apart on the RSSR, 7e-11 at 1e-10 and 1e-12."""

DELTA_TOLERANCE = 1e-9
"""Agreement of the delta's actuator torques [N m] and accelerations [rad/s^2] between the two models."""

FOUR_BAR_COMMON = ("crank_joint", "coupler_joint", "rocker_joint")
RSSR_COMMON = ("crank", "rod_ball")


@pytest.fixture(scope="module")
def four_bars(tmp_path_factory):
    files = partial.four_bar_three_ways(tmp_path_factory.mktemp("four_bar"))
    return {way: closedloop.load_mechanism(*paths, visuals=False) for way, paths in files.items()}


@pytest.fixture(scope="module")
def rssrs(tmp_path_factory):
    files = partial.rssr_three_ways(tmp_path_factory.mktemp("rssr"))
    return {way: closedloop.load_mechanism(*paths, visuals=False) for way, paths in files.items()}


def _indices(mech, joints, space):
    """The velocity ("v") or configuration ("q") indices of ``joints``, in order."""
    out = []
    for name in joints:
        joint = mech.model.joints[closedloop.joint_id(mech.model, name)]
        start, size = (joint.idx_v, joint.nv) if space == "v" else (joint.idx_q, joint.nq)
        out += range(start, start + size)
    return np.array(out)


def _common_v(mech, joints):
    return _indices(mech, joints, "v")


def _common_q(mech, joints):
    return _indices(mech, joints, "q")


def _transfer(source, q, v, target, joints):
    """The target's state with the source's values on the common joints, the rest solved from its closures."""
    q_t = pin.neutral(target.model)
    q_t[_common_q(target, joints)] = q[_common_q(source, joints)]
    fixed = _common_v(target, joints)
    q_t = closedloop.project_configuration(target, q_t, fixed_v=fixed, tol=1e-15).q
    assert np.abs(q_t[_common_q(target, joints)] - q[_common_q(source, joints)]).max() == 0.0
    J = closedloop.closure_jacobian(target, target.create_data(), q_t)
    free = np.setdiff1d(np.arange(target.model.nv), fixed)
    v_t = np.zeros(target.model.nv)
    v_t[fixed] = v[_common_v(source, joints)]
    v_t[free] = -np.linalg.lstsq(J[:, free], J[:, fixed] @ v_t[fixed], rcond=None)[0]
    assert np.abs(J @ v_t).max() < 1e-12  # the common joints' velocity determines the rest
    return q_t, v_t


def _start(mechs, joints, theta, theta_dot, guess):
    """An assembled state of the point cut, and the same state in the other cuts."""
    point = mechs["point"]
    q0 = pin.neutral(point.model)
    for name, value in guess.items():
        q0[point.joint_index_q(name)] = value
    q = closedloop.assemble(point, theta, q0).q
    v = closedloop.consistent_velocity(point, point.create_data(), q, theta_dot)
    v = v + closedloop.internal_modes(point, closedloop.closure_jacobian(point, point.create_data(), q)).sum(axis=1) * 0.7
    return {way: (q, v) if way == "point" else _transfer(point, q, v, mech, joints) for way, mech in mechs.items()}


CASES = {
    "four_bar": ("four_bars", FOUR_BAR_COMMON, [0.4], [2.0], {"coupler_joint": 0.5}, [0.3]),
    "rssr": ("rssrs", RSSR_COMMON, [0.3], [-1.5], {}, [0.05]),
}


@pytest.fixture(params=list(CASES))
def three_ways(request):
    """(name, {cut: mechanism}, common joints, {cut: (q, v)}, tau) of each mechanism cut three ways."""
    fixture, joints, theta, theta_dot, guess, tau = CASES[request.param]
    mechs = request.getfixturevalue(fixture)
    return request.param, mechs, joints, _start(mechs, joints, theta, theta_dot, guess), np.array(tau)


@pytest.mark.parametrize("offset", OFFSETS)
def test_partial_rows_and_drift_are_the_derivatives_of_the_residual(four_bars, rssrs, tmp_path_factory, offset, rng):
    """J v and Jdot v of hinge, cylinder, planar and distance closures match finite differences, on and off the closures."""
    mechs = [four_bars["hinge"], rssrs["hinge"], _delta(tmp_path_factory)[0]]
    mechs += _kinds_on_rssr(tmp_path_factory)
    for mech in mechs:
        model, data = mech.model, mech.create_data()
        q0 = pin.neutral(model)
        q0[mech.actuated_q] = 0.2
        q0 = closedloop.project_configuration(mech, q0, fixed_v=mech.actuated_v).q
        q = _off_closures(mech, q0, offset, rng)
        worst_J = worst_drift = 0.0
        for _ in range(3):
            v = rng.normal(size=model.nv)
            along = lambda s: pin.integrate(model, q, s * v)  # noqa: E731
            fd_rate = _derivative(lambda s: closedloop.closure_residual(mech, data, along(s)))
            fd_drift = _derivative(lambda s: closedloop.closure_jacobian(mech, data, along(s)) @ v)
            rate, drift = closedloop.closure_jacobian(mech, data, q) @ v, closedloop.closure_drift(mech, data, q, v)
            worst_J = max(worst_J, np.abs(rate - fd_rate).max() / np.abs(fd_rate).max())
            worst_drift = max(worst_drift, np.abs(drift - fd_drift).max() / np.abs(fd_drift).max())
        kinds = sorted({c.kind for c in mech.closures})
        print(f"{mech.model.name} {kinds} at |r| = {offset:.0e}: J v {worst_J:.1e}, Jdot v {worst_drift:.1e}")
        assert worst_J < FD_TOLERANCE and worst_drift < FD_TOLERANCE


def _kinds_on_rssr(tmp_path_factory):
    """The RSSR's hinge cut loaded with a cylinder and with a planar closure instead: the other axial kinds' rows."""
    files = partial.rssr_three_ways(tmp_path_factory.mktemp("rssr_kinds"))
    urdf, closures = files["hinge"]
    text = closures.read_text()
    out = []
    for kind in ("cylinder", "planar"):
        path = closures.with_name(f"{kind}.toml")
        path.write_text(text.replace('kind = "hinge"', f'kind = "{kind}"'))
        out.append(closedloop.load_mechanism(urdf, path, visuals=False))
    return out


def test_three_cuts_give_the_same_constrained_dynamics(three_ways):
    """Hinge closure, revolute-in-tree + weld, and 3D point: the same exact accelerations of the common joints to 1e-10.

    The exact KKT solve is the constrained dynamics itself; lcaba (the point
    and weld cuts' forward_dynamics) meets it to its own relative accuracy,
    MU_SELECTION_ACCURACY, checked here too.
    """
    from rrc_rrs_pin.closedloop._forward import MU_SELECTION_ACCURACY

    name, mechs, joints, states, tau = three_ways
    accelerations = {}
    for way, mech in mechs.items():
        q, v = states[way]
        exact = closedloop.kkt_acceleration(mech, mech.create_data(), q, v, mech.selection.T @ tau)
        fast = closedloop.forward_dynamics(mech, q, v, tau).a
        assert np.abs(fast - exact).max() <= MU_SELECTION_ACCURACY * max(1.0, np.abs(exact).max())
        accelerations[way] = exact[_common_v(mech, joints)]
    for way in ("hinge", "weld"):
        error = np.abs(accelerations[way] - accelerations["point"]).max()
        size = max(1.0, np.abs(accelerations["point"]).max())
        print(f"{name}: {way} vs point, common accelerations differ by {error:.1e} (size {size:.2f})")
        assert error < DYNAMICS_TOLERANCE * size


def test_three_cuts_give_the_same_inverse_dynamics(three_ways):
    """The torque for one consistent motion is the same in the three cuts, and the exact FD(ID(a)) = a in each."""
    name, mechs, joints, states, _ = three_ways
    taus = {}
    for way, mech in mechs.items():
        q, v = states[way]
        a = closedloop.consistent_acceleration(mech, mech.create_data(), q, v, [1.5])
        inverse = closedloop.inverse_dynamics(mech, q, v, a)
        taus[way] = inverse.tau
        exact = closedloop.kkt_acceleration(mech, mech.create_data(), q, v, mech.selection.T @ inverse.tau)
        assert np.abs(exact - inverse.a).max() < ROUND_TRIP_TOLERANCE * max(1.0, np.abs(inverse.a).max())
    assert abs(taus["hinge"][0] - taus["point"][0]) < DYNAMICS_TOLERANCE
    assert abs(taus["weld"][0] - taus["point"][0]) < DYNAMICS_TOLERANCE


def _angle_error(mechs, sims, joints, reference="point"):
    """Largest difference of the common joints' angles between each cut and the reference cut [rad]."""
    point = mechs[reference]
    worst = {}
    for way in set(mechs) - {reference}:
        mech, error = mechs[way], 0.0
        for name in joints:
            a, b = point.model.joints[closedloop.joint_id(point.model, name)], mech.model.joints[closedloop.joint_id(mech.model, name)]
            qa, qb = sims[reference].q[:, a.idx_q : a.idx_q + a.nq], sims[way].q[:, b.idx_q : b.idx_q + b.nq]
            if a.nq == 1:
                error = max(error, float(np.abs(qa - qb).max()))
            else:  # a ball joint's quaternion: the angle of the relative rotation
                for x, y in zip(qa, qb):
                    error = max(error, float(np.linalg.norm(pin.log3(pin.Quaternion(x).matrix().T @ pin.Quaternion(y).matrix()))))
        worst[way] = error
    return worst


def test_three_cuts_give_the_same_motion_over_one_second(three_ways):
    """A passive 1 s swing from the same state: the common joints' angles agree to 1e-8 rad at every output time.

    Each cut has its own tree coordinates (the RSSR's point cut has its
    rocker on a world revolute, the others on a ball on the rod; the weld
    adds the pin's angle), so each integration has its own truncation error:
    fixed-step RK4 at 1 ms leaves the RSSR's cuts 2.9e-6 rad apart (2.4e-7 at
    0.5 ms, 1.6e-8 at 0.25 ms: fourth order). Dormand-Prince at rtol 1e-9,
    atol 1e-10 brings each within ~1e-10 of the one motion.
    """
    name, mechs, joints, states, _ = three_ways
    sims = {}
    for way, mech in mechs.items():
        q, v = states[way]
        sims[way] = closedloop.simulate(mech, q, v, lambda t, q, v: np.zeros(1), dt=0.01, duration=1.0, rtol=MOTION_RTOL, atol=MOTION_ATOL)
        assert sims[way].closure_drift < 1e-9
    worst = _angle_error(mechs, sims, joints)
    swing = float(np.ptp(sims["point"].q[:, mechs["point"].actuated_q]))
    steps = {way: sim.steps for way, sim in sims.items()}
    print(f"{name}: the crank swings through {swing:.2f} rad; largest angle difference from the point cut {worst}; steps {steps}")
    assert swing > 0.1  # the motion is not trivial
    assert max(worst.values()) < MOTION_TOLERANCE


# --- The delta with distance rods -------------------------------------------------------

DELTA_THETA = np.array([[0.1, -0.05, 0.2], [0.15, 0.0, 0.1], [0.2, 0.05, 0.0]])


def _delta(tmp_path_factory):
    folder = tmp_path_factory.mktemp("delta")
    distance = closedloop.load_mechanism(*partial.distance_delta(folder / "distance"), visuals=False)
    ball = closedloop.load_mechanism(*partial.ball_delta_massless().write(folder / "ball"), visuals=False)
    return distance, ball


def test_distance_delta_has_mobility_three_and_no_internal_modes(tmp_path_factory):
    """Six distance rods on a floating platform: rank 6, mobility 3, no spin modes (the ball delta has six)."""
    distance, ball = _delta(tmp_path_factory)
    for theta in DELTA_THETA:
        report = closedloop.mobility_report(distance, closedloop.assemble(distance, theta).q)
        assert (report.nv, report.rows, report.rank, report.mobility, report.internal) == (9, 6, 6, 3, ())
    assert len(closedloop.mobility_report(ball, closedloop.assemble(ball, DELTA_THETA[0]).q).internal) == 6


def test_distance_delta_agrees_with_the_ball_delta(tmp_path_factory):
    """Same actuator motion: the same torques (to 1e-9), and the distance delta's forward dynamics gives theta_ddot back."""
    distance, ball = _delta(tmp_path_factory)
    t = np.linspace(0.0, 1.0, 5)[:, None]
    theta = 0.1 + 0.2 * np.sin(2.0 * t + np.array([0.0, 1.0, 2.0]))
    theta_dot = 0.4 * np.cos(2.0 * t + np.array([0.0, 1.0, 2.0]))
    theta_ddot = -0.8 * np.sin(2.0 * t + np.array([0.0, 1.0, 2.0]))
    rods = closedloop.trajectory_inverse_dynamics(distance, theta, theta_dot, theta_ddot)
    balls = closedloop.trajectory_inverse_dynamics(ball, theta, theta_dot, theta_ddot)
    error = np.abs(rods.tau - balls.tau).max()
    print(f"delta torques {np.abs(balls.tau).max():.3f} N m, distance vs ball differ by {error:.1e}")
    assert error < DELTA_TOLERANCE
    for q, v, tau, wanted in zip(rods.q, rods.v, balls.tau, theta_ddot):
        assert np.abs(closedloop.forward_dynamics(distance, q, v, tau).theta_ddot - wanted).max() < DELTA_TOLERANCE
    # The rod tensions: the distance closures' reactions balance the platform (one scalar per rod, [N]).
    assert rods.reactions.shape == (len(t), 6)


# --- Files and bad input -----------------------------------------------------------------


def test_robot_yaml_takes_partial_kinds_with_axes_and_distances(tmp_path):
    """robot.yaml's type takes HINGE/DISTANCE..., with optional axis and distance lists; normalised axes."""
    path = tmp_path / "robot.yaml"
    path.write_text(
        "closed_loop: [[a, b], [c, d], [e, f]]\ntype: [HINGE, distance, 3D]\nname_mot: [m]\n"
        "axis: [[0, 2, 0], null, null]\ndistance: [null, 0.3, null]\n"
    )
    spec = ClosureSpec.from_file(path)
    assert [(c.kind, c.axis, c.distance, c.rows) for c in spec.closures] == [
        ("hinge", (0.0, 1.0, 0.0), None, 5), ("distance", None, 0.3, 1), ("3d", None, None, 3)
    ]  # fmt: skip
    path.write_text("closed_loop: [[a, b]]\ntype: [cylinder]\nname_mot: [m]\n")
    assert ClosureSpec.from_file(path).closures[0].axis == DEFAULT_AXIS


@pytest.mark.parametrize(
    "entry, message",
    [
        ({"kind": "distance", "distance": 0.0}, r"distance 0.0 m must be finite and > 0"),
        ({"kind": "distance", "distance": -0.2}, r"distance -0.2 m must be finite and > 0"),
        ({"kind": "distance"}, r"needs 'distance'"),
        ({"kind": "hinge", "axis": [0, 0, 0]}, r"axis \[0.0, 0.0, 0.0\] has length 0; it must be longer than 1e-09"),
        ({"kind": "cylinder", "axis": [1, 2]}, r"axis \[1, 2\] must be 3 finite numbers"),
        ({"kind": "planar", "axis": "z"}, r"axis 'z' must be 3 numbers"),
        ({"kind": "3d", "axis": [0, 0, 1]}, r"a 3d closure takes no axis"),
        ({"kind": "hinge", "distance": 0.1}, r"a hinge closure takes no distance"),
        ({"kind": "hinge", "axes": [0, 0, 1]}, r"unknown key\(s\) axes"),
    ],
)
def test_bad_partial_closures_are_one_line(entry, message):
    """A zero distance, a zero-length axis, a misplaced key: one ParameterError line naming the value and the limit."""
    with pytest.raises(ParameterError, match=message) as error:
        ClosureSpec.from_mapping({"actuated": ["m"], "closure": [{"name": "c", "frame1": "a", "frame2": "b", **entry}]})
    assert "\n" not in str(error.value) and "closure 'c'" in str(error.value)


def test_partial_closures_refuse_pinocchios_local_jacobian_and_constraint_dynamics(four_bars):
    """Pinocchio's constraint classes cannot hold 5 rows: the routes through them say so in one line."""
    mech = four_bars["hinge"]
    with pytest.raises(ParameterError, match="no Pinocchio constraint Jacobian"):
        closedloop.closure_jacobian(mech, mech.create_data(), pin.neutral(mech.model), world=False)
    with pytest.raises(ParameterError, match="constraintDynamics cannot hold a partial closure"):
        closedloop.DynamicsSolver(mech).constraint_dynamics(pin.neutral(mech.model), np.zeros(3), np.zeros(1))
