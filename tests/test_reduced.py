"""The reduced-coordinate simulator against Pinocchio's tree terms and the constrained simulator."""

import numpy as np
import pinocchio as pin
import pytest

from rrc_rrs_pin.rrc_rrs import _reduced_terms as terms
from rrc_rrs_pin.rrc_rrs import dynamics, kinematics, reduced
from rrc_rrs_pin.errors import ClosureError, ParameterError, SingularConfigurationError, UnreachablePoseError
from rrc_rrs_pin.rrc_rrs.grid_law import GridTorqueLaw
from rrc_rrs_pin.rrc_rrs.trajectory import CycloidTrajectory
from rrc_rrs_pin.rrc_rrs.working_modes import WorkingMode

from .conftest import random_poses

TERMS_TOLERANCE = 1e-12
"""Relative agreement of the closed-form H^T M H and H^T rnea with Pinocchio's: rounding of O(10) operations."""

CONSTRAINED_TOLERANCE = 1e-9
"""Reduced RK4 against the constrained simulator over 2 s [rad] (the issue's acceptance)."""

EULER_TOLERANCE = 1e-6
"""Semi-implicit Euler at 1 ms against RK4 over the paper's 20 s [rad] (the issue's acceptance)."""

DT = 1e-3


def _matrix(m):
    m00, m01, m02, m11, m12, m22 = m
    return np.array([[m00, m01, m02], [m01, m11, m12], [m02, m12, m22]], dtype=float)


@pytest.mark.parametrize("mode", WorkingMode.all(), ids=str)
def test_closed_form_terms_equal_pinocchio_crba_and_rnea(mech, rng, mode):
    """H^T M H and H^T rnea(q, v, a0) of the kernel equal Pinocchio's on the URDF tree, with H, a0 from kinematics."""
    kc = terms.ReducedConstants.from_parameters(mech.params, mode)
    data = mech.create_data()
    for x in random_poses(rng, 5):
        xd = rng.normal(size=3) * np.array([0.2, 0.2, 1.0])
        m, b, _, _ = terms.evaluate(kc, tuple(x), tuple(xd), terms.SCALAR)
        motion = kinematics.tree_motion(mech, x, xd, np.zeros(3), mode)
        H = np.stack([kinematics.tree_motion(mech, x, e, np.zeros(3), mode).v[0] for e in np.eye(3)], axis=1)
        Mx = H.T @ pin.crba(mech.model, data, motion.q[0]) @ H
        bias = H.T @ pin.rnea(mech.model, data, motion.q[0], motion.v[0], motion.a[0])
        assert np.abs(_matrix(m) - Mx).max() <= TERMS_TOLERANCE * np.abs(Mx).max()
        assert np.abs(np.array(b) - bias).max() <= TERMS_TOLERANCE * np.abs(bias).max()


def test_batched_kernel_equals_scalar_kernel(mech, rng):
    """The kernel on arrays (B,) gives the scalar kernel's numbers, sample by sample."""
    kc = terms.ReducedConstants.from_parameters(mech.params, reduced.PAPER_MODE)
    X, XD = random_poses(rng, 6), rng.normal(size=(6, 3))
    m, b, _, (reach, sin_knee) = terms.evaluate(kc, X.T, XD.T, terms.VECTOR)
    assert np.all(reach > 0) and np.all(sin_knee > kinematics.LEG_SINGULARITY_TOLERANCE)
    for k in range(len(X)):
        ms, bs, _, _ = terms.evaluate(kc, tuple(X[k]), tuple(XD[k]), terms.SCALAR)
        np.testing.assert_allclose([np.broadcast_to(e, (6,))[k] for e in m], ms, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose([e[k] for e in b], bs, rtol=1e-14)


def test_velocity_map_and_reduced_state_invert_each_other(mech, rng):
    """v = H(x) x_dot is kinematics' tree velocity, and reduced_state recovers (x, x_dot) from (q, v)."""
    for x in random_poses(rng, 3):
        xd = rng.normal(size=3)
        motion = kinematics.tree_motion(mech, x, xd, np.zeros(3))
        np.testing.assert_allclose(reduced.velocity_map(mech, x) @ xd, motion.v[0], atol=1e-13)
        x_back, xd_back = reduced.reduced_state(mech, motion.q[0], motion.v[0])
        np.testing.assert_allclose(x_back, x, atol=1e-13)
        np.testing.assert_allclose(xd_back, xd, atol=1e-12)


def test_reduced_state_rejects_states_off_the_closures(mech):
    """A q off its pose's closed-form configuration, or a v breaking J_c v = 0, is a ClosureError."""
    motion = kinematics.tree_motion(mech, kinematics.CENTRE_POSE, [0.1, 0.0, 0.2], np.zeros(3))
    q, v = motion.q[0].copy(), motion.v[0].copy()
    q[mech.joint_index_q("leg1_knee")] += 1e-3
    with pytest.raises(ClosureError, match="closed-form configuration"):
        reduced.reduced_state(mech, q, motion.v[0])
    v[mech.joint_index_v("leg3_roll")] += 1e-3
    with pytest.raises(ClosureError, match="breaks the closures"):
        reduced.reduced_state(mech, motion.q[0], v)


@pytest.fixture(scope="module")
def perturbed_start(mech):
    """A start 3 mm / 0.01 rad off the paper's trajectory, moving: the PD must work, so the runs differ from the plan."""
    trajectory = CycloidTrajectory()
    x0, xd0 = reduced.reduced_state(mech, *kinematics.trajectory_state(mech, trajectory, 0.0))
    return trajectory, x0 + np.array([0.003, -0.002, 0.01]), xd0 + np.array([0.01, 0.0, -0.02])


@pytest.fixture(scope="module")
def constrained_run(mech, perturbed_start):
    """The constrained reference over 2 s from the perturbed start, with the computed-torque law it used."""
    trajectory, x0, xd0 = perturbed_start
    law = dynamics.computed_torque(mech, trajectory, DT, duration=2.0)
    q0 = kinematics.inverse_kinematics(mech, x0).q
    v0 = reduced.velocity_map(mech, x0) @ xd0
    return law, dynamics.simulate(mech, q0, v0, law, dt=DT, duration=2.0, method="rk4")  # the same fixed-step method


@pytest.mark.parametrize("route", reduced.ROUTES)
def test_reduced_rk4_matches_the_constrained_simulator(mech, perturbed_start, constrained_run, route):
    """Reduced RK4 follows dynamics.simulate (lcaba + projection) to 1e-9 rad over 2 s, on both routes."""
    trajectory, x0, xd0 = perturbed_start
    law, reference = constrained_run
    run = reduced.simulate_reduced(mech, x0, xd0, law, dt=DT, duration=2.0, route=route)
    theta, theta_ref = dynamics.actuator_angles(mech, run.q), dynamics.actuator_angles(mech, reference.q)
    assert np.abs(theta - theta_ref).max() <= CONSTRAINED_TOLERANCE
    assert np.abs(run.q - reference.q).max() <= CONSTRAINED_TOLERANCE
    assert np.abs(run.tau - reference.tau).max() <= 400.0 * CONSTRAINED_TOLERANCE  # Kp times the angle budget
    assert run.closure_drift < 1e-14  # no drift by construction
    # The start was off the plan and the PD pulled it back: the runs compared are not the plan itself.
    planned = kinematics.solve_legs(mech.params, trajectory.sample(run.t).pose)[0]
    assert np.abs(theta - planned).max() > 1e-3


def test_lean_law_gives_the_tabulated_laws_run(mech, perturbed_start):
    """GridTorqueLaw (through its actuators method) and TabulatedTorqueLaw (through law(t, q, v)) give the same run."""
    trajectory, x0, xd0 = perturbed_start
    tabulated = dynamics.computed_torque(mech, trajectory, DT, duration=0.3)
    lean = GridTorqueLaw.computed_torque(mech, trajectory, DT, duration=0.3)
    a = reduced.simulate_reduced(mech, x0, xd0, tabulated, dt=DT, duration=0.3)
    b = reduced.simulate_reduced(mech, x0, xd0, lean, dt=DT, duration=0.3)
    assert np.abs(a.q - b.q).max() < 1e-12
    assert np.abs(a.tau - b.tau).max() < 1e-10


def test_euler_at_1ms_tracks_rk4_over_the_papers_20s(mech):
    """With the default PD (Kp = 400, Kd = 20), semi-implicit Euler at 1 ms stays within 1e-6 rad of RK4 over 20 s."""
    trajectory = CycloidTrajectory()
    law = GridTorqueLaw.computed_torque(mech, trajectory, DT)
    assert (law.kp, law.kd) == (400.0, 20.0)
    x0, xd0 = reduced.reduced_state(mech, *kinematics.trajectory_state(mech, trajectory, 0.0))
    rk4 = reduced.simulate_reduced(mech, x0, xd0, law, dt=DT, duration=trajectory.duration)
    euler = reduced.simulate_reduced(mech, x0, xd0, law, dt=DT, duration=trajectory.duration, integrator="euler")
    assert rk4.t[-1] == pytest.approx(20.0)
    gap = np.abs(dynamics.actuator_angles(mech, euler.q) - dynamics.actuator_angles(mech, rk4.q)).max()
    assert 0 < gap <= EULER_TOLERANCE


def test_leaving_the_workspace_is_a_one_line_error_with_the_time(mech):
    """Zero torque lets the platform fall out of reach: UnreachablePoseError naming the leg and time, not NaN."""
    x0 = kinematics.CENTRE_POSE

    def limp(t, q, v):
        return np.zeros(3)

    with pytest.raises(UnreachablePoseError, match=r"leg \d cannot reach .* at t = ") as caught:
        reduced.simulate_reduced(mech, x0, np.zeros(3), limp, dt=DT, duration=5.0, integrator="euler")
    assert caught.value.time is not None and 0 < caught.value.time < 5.0
    assert "\n" not in str(caught.value)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"integrator": "verlet"}, "integrator 'verlet'"),
        ({"route": "mujoco"}, "route 'mujoco'"),
        ({"dt": 0.0}, "dt and duration"),
        ({"duration": float("nan")}, "dt and duration"),
    ],
)
def test_bad_arguments_are_rejected(mech, kwargs, match):
    """Unknown integrators or routes and bad steps raise ParameterError naming the value."""
    options = {"dt": DT, "duration": 0.01, **kwargs}
    with pytest.raises(ParameterError, match=match):
        reduced.simulate_reduced(mech, kinematics.CENTRE_POSE, np.zeros(3), lambda t, q, v: np.zeros(3), **options)


def test_bad_start_state_is_rejected(mech):
    """A start pose of the wrong shape or with NaN is a ParameterError."""
    with pytest.raises(ParameterError, match="x0 and xd0"):
        reduced.simulate_reduced(mech, [0.0, 0.2], np.zeros(3), lambda t, q, v: np.zeros(3), dt=DT, duration=0.01)


def test_the_scalar_kernel_in_use_equals_the_pure_python_kernel(mech, rng):
    """The kernel simulate_reduced runs (numba's compilation when installed) gives the pure-Python kernel's numbers."""
    kernel, legs_of = terms.scalar_kernel()
    kc = terms.ReducedConstants.from_parameters(mech.params, WorkingMode.from_name("RLR"))
    for x in random_poses(rng, 4):
        xd = rng.normal(size=3)
        args = (kc.b4, kc.m0, kc.Jx, kc.weight, *x.tolist(), *xd.tolist())
        np.testing.assert_allclose(kernel(legs_of(kc), *args), terms.python_kernel(kc.legs, *args), rtol=1e-13, atol=1e-13)


def _leg1_upright(mech):
    """A pose with leg 1's proximal link along u and its distal link vertical: cos(alpha_1) = 0, so det Jx = 0 (a direct singularity)."""
    p = mech.params
    return np.array([p.l11 + p.b1 - p.b3, p.l12, 0.0])


@pytest.mark.parametrize("route", reduced.ROUTES)
def test_a_start_at_a_direct_singularity_is_refused(mech, route):
    """Both routes refuse, before any step, a start where the actuators do not hold the platform."""
    pose = _leg1_upright(mech)
    theta, alpha = kinematics.solve_legs(mech.params, pose)
    assert theta[0] == pytest.approx(0.0, abs=1e-12) and alpha[0] == pytest.approx(np.pi / 2, abs=1e-12)
    with pytest.raises(SingularConfigurationError, match=r"the start is refused: direct-kinematics singularity at \(x_p, z_p, gamma\)"):
        reduced.simulate_reduced(mech, pose, np.zeros(3), lambda t, q, v: np.zeros(3), dt=DT, duration=0.01, route=route)


def test_too_long_a_run_is_refused_before_allocating(mech):
    """A step count past the work limit names the product, the limit and the keyword to raise it."""
    with pytest.raises(ParameterError, match=r"= 100000001 x 1 x 21 = 2\.1e\+09 values exceed the work limit of 5e\+07; .*max_values="):
        reduced.simulate_reduced(mech, kinematics.CENTRE_POSE, np.zeros(3), lambda t, q, v: np.zeros(3), dt=1e-6, duration=100.0)
