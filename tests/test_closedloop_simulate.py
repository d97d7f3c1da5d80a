"""The closed-loop simulator against an independent reference, and its bookkeeping.

Acceptance of issue 14: on each test mechanism, the 1 s passive swing from
rest under gravity at dt = 1 ms, with the default error-controlled method,
raises nothing, keeps the closures to 1e-8, conserves T + V to 1e-6 of the
peak kinetic energy, and follows SciPy's DOP853 (rtol 1e-11) on MuJoCo's
exact KKT ODE to 1e-6 rad in every joint.
"""

import math

import numpy as np
import pinocchio as pin
import pytest

from rrc_rrs_pin import closedloop
from rrc_rrs_pin.closedloop import ParameterError, SimulationError

from .models.mujoco_reference import MujocoReference
from .models.reference_ode import ReferenceMotion
from .test_closedloop_mechanisms import CASES

DRIFT_TOLERANCE = 1e-8  # [m, rad]: the acceptance bound; measured 5e-10 to 6e-9
ENERGY_TOLERANCE = 1e-6  # of the peak kinetic energy: the acceptance bound; measured 1e-8 to 7e-8
PATH_TOLERANCE = 1e-6  # [rad]: the acceptance bound on every joint; measured 8e-9 to 2.3e-7


def _load(name, folder):
    builder, yaml, theta, guess = CASES[name]
    spec = builder()
    urdf, closures = spec.write(folder, yaml=yaml)
    mech = closedloop.load_mechanism(urdf, closures, visuals=False)
    q_guess = pin.neutral(mech.model)
    for joint, value in guess.items():
        q_guess[mech.joint_index_q(joint)] = value
    return spec, mech, closedloop.assemble(mech, theta, q_guess).q


def _zero(mech):
    na = len(mech.actuated)
    return lambda t, q, v: np.zeros(na)


def _path_error(mech, sim, reference):
    """Largest joint-space distance (pin.difference: angles, ball rotation vectors) from the reference [rad]."""
    return max(float(np.abs(pin.difference(mech.model, reference.state(t)[0], q)).max()) for t, q in zip(sim.t, sim.q))


@pytest.fixture(scope="module", params=list(CASES))
def swing(request, tmp_path_factory):
    """(name, mechanism, the default simulation of the 1 s passive swing, its reference)."""
    spec, mech, q0 = _load(request.param, tmp_path_factory.mktemp(request.param))
    v0 = np.zeros(mech.model.nv)
    sim = closedloop.simulate(mech, q0, v0, _zero(mech), dt=1e-3, duration=1.0)
    reference = ReferenceMotion(MujocoReference(spec, mech.model), mech.model, q0, v0, 1.0)
    return request.param, mech, sim, reference


def test_passive_swing_meets_the_acceptance_bounds(swing):
    """Default simulate: no error, drift <= 1e-8, energy error <= 1e-6 of peak T, joints within 1e-6 rad of DOP853."""
    name, mech, sim, reference = swing
    energy = closedloop.mechanical_energy(mech, sim.q, sim.v)
    kinetic = energy - closedloop.mechanical_energy(mech, sim.q, np.zeros_like(sim.v))
    energy_error = np.abs(energy - energy[0]).max() / kinetic.max()
    path = _path_error(mech, sim, reference)
    print(
        f"{name}: {sim.method} {sim.steps} steps ({sim.rejected} rejected, {sim.smallest_step:.2g}..{sim.largest_step:.2g} s), "
        f"{sim.evaluations} evaluations, {sim.projections}+{sim.velocity_projections} projections; drift {sim.closure_drift:.2g}, "
        f"energy {energy_error:.2g}, path {path:.2g} rad (reference: {reference.evaluations} evaluations)"
    )
    assert sim.method == "dopri5" and len(sim.t) == 1001 and sim.t[-1] == pytest.approx(1.0)
    assert kinetic.max() > 0.1  # it swings
    assert sim.closure_drift <= DRIFT_TOLERANCE
    assert energy_error <= ENERGY_TOLERANCE
    assert path <= PATH_TOLERANCE


def test_the_result_reports_the_integrators_work(swing):
    """Steps, rejections, the step range and the evaluations are counted and consistent."""
    _, _, sim, _ = swing
    assert sim.steps > 0 and sim.rejected >= 0
    assert 0 < sim.smallest_step <= sim.largest_step <= 1.0
    # DOPRI5 is FSAL: 6 new stages per try, 7 after a projection; plus the starting-step probe.
    tries = sim.steps + sim.rejected
    assert 6 * tries <= sim.evaluations <= 7 * tries + 2
    assert sim.fallbacks == 0  # the exact solve has no fallback
    assert set(sim.closest_singularity) <= {"direct", "inverse"}


@pytest.fixture(scope="module")
def five_bar(tmp_path_factory):
    return _load("five_bar", tmp_path_factory.mktemp("five_bar"))


def test_fixed_rk4_stays_available_and_agrees(five_bar):
    """method="rk4" takes exactly one step per dt (lcaba) and stays within 1e-5 rad of dopri5 over 0.2 s."""
    _, mech, q0 = five_bar
    v0 = np.zeros(mech.model.nv)
    rk4 = closedloop.simulate(mech, q0, v0, _zero(mech), dt=1e-3, duration=0.2, method="rk4")
    dopri = closedloop.simulate(mech, q0, v0, _zero(mech), dt=1e-3, duration=0.2)
    assert rk4.method == "rk4" and rk4.steps == 200 and rk4.rejected == 0 and rk4.smallest_step == pytest.approx(1e-3)
    assert 800 <= rk4.evaluations <= 801
    assert np.abs(rk4.q - dopri.q).max() < 1e-5


def test_a_duration_off_the_grid_is_refused(five_bar):
    """A duration that is not a whole number of dt is refused in one line naming both and the nearest choices."""
    _, mech, q0 = five_bar
    with pytest.raises(ParameterError, match=r"duration 0\.1005 s is not a whole number of steps.*pass 0\.1 s or 0\.101"):
        closedloop.simulate(mech, q0, np.zeros(4), _zero(mech), dt=1e-3, duration=0.1005)


def test_a_start_off_the_closures_is_refused(five_bar):
    """q0 off the closures or v0 breaking them is refused, naming the residual and the fix."""
    _, mech, q0 = five_bar
    off = q0.copy()
    off[mech.joint_index_q("left_elbow")] += 1e-6
    with pytest.raises(ParameterError, match=r"simulate: q0 is off the closures: residual .* above the tolerance 1e-09; build q0 with closedloop.assemble"):
        closedloop.simulate(mech, off, np.zeros(4), _zero(mech), dt=1e-3, duration=0.01)
    with pytest.raises(ParameterError, match=r"simulate: v0 breaks the closures: .* above the tolerance .*consistent_velocity"):
        closedloop.simulate(mech, q0, np.array([1.0, 0.0, 0.0, 0.0]), _zero(mech), dt=1e-3, duration=0.01)


def test_bad_options_are_refused(five_bar):
    """Unknown method, law timing, singularity policy, forward solve; lcaba under Baumgarte."""
    _, mech, q0 = five_bar
    args = (mech, q0, np.zeros(4), _zero(mech))
    for option, value in (("method", "rk45"), ("law_timing", "discrete"), ("on_singularity", "ignore"), ("forward", "aba")):
        with pytest.raises(ParameterError, match=f"{option} '{value}' is not one of"):
            closedloop.simulate(*args, dt=1e-3, duration=0.01, **{option: value})
    with pytest.raises(ParameterError, match="lcaba ignores Baumgarte"):
        closedloop.simulate(*args, dt=1e-3, duration=0.01, stabilisation="baumgarte", forward="lcaba")
    with pytest.raises(ParameterError, match="control_period 0.0015 s is not a whole number"):
        closedloop.simulate(*args, dt=1e-3, duration=0.01, method="rk4", law_timing="sampled", control_period=1.5e-3)


def test_a_sampled_law_is_held_between_samples_and_recorded(five_bar):
    """law_timing="sampled" at 100 Hz: the law is called on the state at each 10 ms sample only, tau is held, and recorded."""
    _, mech, q0 = five_bar
    calls = []

    def law(t, q, v):
        calls.append(t)
        return np.array([2.0 * math.sin(20 * t), -1.0 * q[0]])

    sim = closedloop.simulate(mech, q0, np.zeros(4), law, dt=1e-3, duration=0.1, law_timing="sampled", control_period=0.01)
    assert np.allclose(calls, 0.01 * np.arange(11), atol=1e-12)  # 0, 10 ms, ..., 100 ms, nothing in between
    for k, t in enumerate(sim.t):
        sample = int(math.floor(t / 0.01 + 1e-9))
        expected = law(0.01 * sample, sim.q[10 * sample], sim.v[10 * sample])  # the state at the sample, stored
        assert np.allclose(sim.tau[k], expected, rtol=0, atol=1e-12), k


def test_a_continuous_law_is_recorded_as_applied(five_bar):
    """law_timing="continuous": Simulation.tau[k] is the law at (t_k, q_k, v_k)."""
    _, mech, q0 = five_bar

    def law(t, q, v):
        return np.array([math.cos(30 * t), 0.5 * v[0]])

    sim = closedloop.simulate(mech, q0, np.zeros(4), law, dt=1e-3, duration=0.05)
    for k in range(len(sim.t)):
        assert np.array_equal(sim.tau[k], law(sim.t[k], sim.q[k], sim.v[k]))


def test_velocity_projection_is_the_smallest_kinetic_energy_change(five_bar):
    """The projected v has J v = 0 and equals v - M^-1 J^T (J M^-1 J^T)^-1 J v (M invertible here)."""
    from rrc_rrs_pin.closedloop._simulate import _Run

    _, mech, q0 = five_bar
    solver = closedloop.DynamicsSolver(mech)
    run = _Run(mech, _zero(mech), solver, "exact", None, True, 1e-10)
    v = np.random.default_rng(5).normal(size=4)
    data = mech.create_data()
    J = closedloop.closure_jacobian(mech, data, q0)
    M = pin.crba(mech.model, data, q0)
    M = np.triu(M) + np.triu(M, 1).T
    Minv_JT = np.linalg.solve(M, J.T)
    expected = v - Minv_JT @ np.linalg.lstsq(J @ Minv_JT, J @ v, rcond=None)[0]
    y, _, changed = run.stabilise(np.concatenate([q0, v]), 0.0)
    assert changed and run.velocity_projections == 1 and run.projections == 0
    assert np.abs(J @ y[4:]).max() < 1e-12
    assert np.abs(y[4:] - expected).max() < 1e-12
    euclidean = v - np.linalg.lstsq(J, J @ v, rcond=None)[0]
    assert np.abs(euclidean - expected).max() > 1e-3  # the metric matters here


class _CountingSolver(closedloop.DynamicsSolver):
    """A solver that counts its exact solves and can break after a number of them."""

    def __init__(self, mech, break_after=None, error=np.linalg.LinAlgError):
        super().__init__(mech)
        self.calls, self.break_after, self.error = 0, break_after, error

    def kkt(self, q, v, tau, *, baumgarte=None):
        self.calls += 1
        self.gains = baumgarte
        if self.break_after is not None and self.calls > self.break_after:
            raise self.error("SVD did not converge")
        return super().kkt(q, v, tau, baumgarte=baumgarte)


def test_baumgarte_uses_the_callers_solver(five_bar):
    """stabilisation="baumgarte" runs the caller's solver with the gains, in the exact solve, and holds the loop."""
    _, mech, q0 = five_bar
    solver = _CountingSolver(mech)
    sim = closedloop.simulate(
        mech, q0, np.zeros(4), _zero(mech), dt=1e-3, duration=0.05, stabilisation="baumgarte", baumgarte=(100.0, 20.0), solver=solver
    )
    assert solver.calls == sim.evaluations > 0 and solver.gains == (100.0, 20.0)
    assert sim.projections == sim.velocity_projections == 0
    assert sim.closure_drift < 1e-8


def test_a_linalg_error_in_a_step_becomes_a_simulation_error_with_the_motion(five_bar):
    """numpy's LinAlgError inside a fixed step is a SimulationError naming the step, with the motion before it."""
    _, mech, q0 = five_bar
    solver = _CountingSolver(mech, break_after=4 * 30)  # rk4: 4 solves a step, so step 31 breaks
    with pytest.raises(SimulationError, match=r"step from t = 0\.03 s to 0\.031 s .*LinAlgError: SVD did not converge") as error:
        closedloop.simulate(mech, q0, np.zeros(4), _zero(mech), dt=1e-3, duration=0.1, method="rk4", forward="exact", solver=solver)
    assert isinstance(error.value.cause, np.linalg.LinAlgError)
    assert error.value.time == pytest.approx(0.03)
    assert len(error.value.partial.t) == 31 and np.isfinite(error.value.partial.q).all()


def test_lcaba_fallbacks_are_counted(five_bar):
    """With a damping far too large lcaba stops at its cap; each exact redo is counted in the result."""
    _, mech, q0 = five_bar
    solver = closedloop.DynamicsSolver(mech, mu=1e6)
    sim = closedloop.simulate(mech, q0, np.zeros(4), _zero(mech), dt=1e-3, duration=0.01, method="rk4", solver=solver)
    assert sim.fallbacks == solver.fallbacks == sim.evaluations == 40


def test_an_error_controlled_run_that_fails_keeps_the_motion_before_the_failing_step(five_bar):
    """A law that breaks at t = 0.05 s stops dopri5 in the internal step that reaches it, with every sample before it."""
    _, mech, q0 = five_bar

    def law(t, q, v):
        return np.array([math.nan, 0.0]) if t >= 0.05 else np.zeros(2)

    with pytest.raises(SimulationError, match=r"in the step from t = .* s \(output sample \d+ of 200, .* s long\): the torque law returned") as error:
        closedloop.simulate(mech, q0, np.zeros(4), law, dt=1e-3, duration=0.2)
    partial = error.value.partial
    assert isinstance(error.value.cause, ParameterError)
    assert error.value.time < 0.05 and partial.t[-1] <= error.value.time + 1e-12
    assert len(partial.t) == int(error.value.time / 1e-3 + 1e-9) + 1  # every sample up to the failing step's start
    assert partial.steps > 0 and partial.closure_drift <= DRIFT_TOLERANCE


def test_dopri5_continuous_extension_is_fourth_order():
    """dense_increment(s = 1) is the step itself; at s = 0.5 on y' = y its error falls like h^5 (local, 4th order)."""
    from rrc_rrs_pin.closedloop._integrators import DOPRI5, dense_increment, rk_step

    errors = []
    for h in (0.1, 0.05):
        step = rk_step(DOPRI5, lambda t, y: y, 0.0, np.array([1.0]), h)
        assert abs(1.0 + dense_increment(DOPRI5, step, h, 1.0)[0] - step.y[0]) < 1e-15
        errors.append(abs(1.0 + dense_increment(DOPRI5, step, h, 0.5)[0] - math.exp(0.5 * h)))
    assert 2**4.5 < errors[0] / errors[1] < 2**5.5


def test_a_step_that_cannot_be_solved_at_any_length_is_a_simulation_error(five_bar):
    """Torques of 1e300 N m after t = 5 ms make every later stage unsolvable: dopri5 shortens its steps up to 5 ms, then stops there."""
    _, mech, q0 = five_bar

    def law(t, q, v):
        return np.array([1e300, -1e300]) if t > 0.005 else np.zeros(2)

    with pytest.raises(SimulationError, match=r"in the step from t = 0\.005 s .* long\): the state or the torques are not finite") as error:
        closedloop.simulate(mech, q0, np.zeros(4), law, dt=1e-3, duration=0.01)
    partial = error.value.partial
    assert isinstance(error.value.cause, closedloop.ForwardDynamicsError)
    assert 0.005 - 1e-9 < error.value.time <= 0.005
    assert partial.rejected > 10 and len(partial.t) == int(error.value.time / 1e-3 + 1e-9) + 1
