"""Reduced coordinates of any mechanism (closedloop._coordinates, _reduced, _rollout, _laws) on the five test mechanisms.

The independent routes: the constrained tree simulator ``closedloop.simulate``
(RK4 on (q, v) with lcaba and projection), Pinocchio's constraint-model
kinematics in ``_closures``, the constrained inverse dynamics, and finite
differences of the assembly.
"""

import numpy as np
import pinocchio as pin
import pytest

from rrc_rrs_pin import closedloop

from .models import mechanisms
from .test_closedloop_mechanisms import CASES, INTERNAL_MODES

DT = 1e-3
AGREEMENT_TOLERANCE = 1e-9  # [rad, m]: the acceptance bound, reduced against constrained over 1 s; measured 1e-14 to 3e-11
BATCH_TOLERANCE = 1e-12  # [rad, rad/s, N m]: the acceptance bound, a batch against its single runs; measured 1e-16
FD_TOLERANCE = 1e-6  # relative: central differences of the assembly at step 1e-5 (truncation 1e-10, rounding 1e-7)
SECOND_FD_TOLERANCE = 1e-5  # relative: second central differences at step 1e-3 (see the test)
REFERENCE_TOLERANCE = 1e-6  # [rad]: the acceptance bound, fixed step at 1 ms against an error-controlled integration
ID_TOLERANCE = 1e-8  # relative: the reduced feed-forward against closedloop.inverse_dynamics; measured 1e-12


@pytest.fixture(scope="module", params=list(CASES))
def case(request, tmp_path_factory):
    """(name, mechanism, assembled q, coordinates) for each test mechanism, loaded from files."""
    builder, yaml, theta, guess = CASES[request.param]
    urdf, closures = builder().write(tmp_path_factory.mktemp(request.param), yaml=yaml)
    mech = closedloop.load_mechanism(urdf, closures, visuals=False)
    q_guess = pin.neutral(mech.model)
    for joint, value in guess.items():
        q_guess[mech.joint_index_q(joint)] = value
    q = closedloop.assemble(mech, theta, q_guess).q
    return request.param, mech, q, closedloop.ActuatedCoordinates(mech, q)


def reference_motion(theta0, duration, samples):
    """theta0 + 0.1 (1 - cos(pi k t)) on actuator k: starts at rest, smooth, and moves every actuator differently."""
    t = np.linspace(0.0, duration, samples)
    w = np.pi * np.arange(1, len(theta0) + 1)
    phase = np.outer(t, w)
    return t, theta0 + 0.1 * (1 - np.cos(phase)), 0.1 * w * np.sin(phase), 0.1 * w**2 * np.cos(phase)


def tracking_law(coords, theta0, duration, kp_scale=400.0, kd_scale=40.0):
    """Reduced inverse dynamics plus PD at 20 rad/s on the reduced inertia's smallest eigenvalue (stable at 1 ms on every model)."""
    mech = coords.mech
    p = coords.point(coords.create_data(), theta0, np.zeros(coords.size))
    smallest = np.linalg.eigvalsh(p.H.T @ pin.crba(mech.model, mech.create_data(), p.q) @ p.H).min()
    t, x, xd, xdd = reference_motion(theta0, duration, 2 * int(round(duration / DT)) + 1)
    return closedloop.FeedForwardPD.tracking(coords, t, x, xd, xdd, kp_scale * smallest, kd_scale * smallest), x


def joint_positions(mech, Q):
    """World positions of every joint origin, shape (N, njoints - 1, 3): what an internal spin does not move."""
    data = mech.create_data()
    out = []
    for q in Q:
        pin.forwardKinematics(mech.model, data, q)
        out.append([data.oMi[j].translation.copy() for j in range(1, mech.model.njoints)])
    return np.array(out)


def test_basis_and_bias_meet_the_closures_and_differentiate_the_assembly(case, rng):
    """J H = 0, S H = I, N^T M H = 0; without internal modes H = dq/dx and a0 = d^2/dt^2 q(x + t x_dot), by central differences."""
    name, mech, q, coords = case
    data = coords.create_data()
    x = mech.actuator_angles(q)
    xd = rng.normal(size=coords.size)
    p = coords.point(data, x, xd)
    J = closedloop.closure_jacobian(mech, mech.create_data(), p.q)
    assert np.abs(J @ p.H).max() <= 1e-12 * max(1.0, np.abs(p.H).max())
    assert np.array_equal(p.H[mech.actuated_v], np.eye(coords.size))
    assert np.abs(J @ p.a0 + closedloop.closure_drift(mech, mech.create_data(), p.q, p.v)).max() <= 1e-10
    N = closedloop.internal_modes(mech, J)
    assert N.shape[1] == INTERNAL_MODES[name]
    if N.shape[1]:
        M = pin.crba(mech.model, mech.create_data(), p.q)
        M = np.triu(M) + np.triu(M, 1).T
        assert np.abs(N.T @ M @ p.H).max() <= 1e-12 * np.abs(M).max()
        return
    h = 1e-5  # first differences: truncation 1e-10, assembly rounding 1e-13 / h = 1e-8
    qs = {s: coords.configuration(x + s * h * xd) for s in (-1, 1)}
    first = pin.difference(mech.model, qs[-1], qs[1]) / (2 * h)
    assert np.abs(first - p.H @ xd).max() <= FD_TOLERANCE * np.abs(p.v).max()
    h = 1e-3  # second differences: truncation 1e-6, assembly rounding 1e-13 / h^2 = 1e-7
    qs = {s: coords.configuration(x + s * h * xd) for s in (-1, 0, 1)}
    second = (pin.difference(mech.model, qs[0], qs[1]) + pin.difference(mech.model, qs[0], qs[-1])) / h**2
    assert np.abs(second - p.a0).max() <= SECOND_FD_TOLERANCE * max(1.0, np.abs(p.a0).max())


def test_tracking_feed_forward_is_the_constrained_inverse_dynamics(case):
    """FeedForwardPD.tracking's tau_ff equals closedloop.inverse_dynamics of the same motion (tau is unique)."""
    _, mech, q, coords = case
    theta0 = mech.actuator_angles(q)
    t, x, xd, xdd = reference_motion(theta0, 0.2, 5)
    law = closedloop.FeedForwardPD.tracking(coords, t, x, xd, xdd, 0.0, 0.0)
    data = coords.create_data()
    for k in range(len(t)):
        p = coords.point(data, x[k], xd[k])
        tau = closedloop.inverse_dynamics(mech, p.q, p.v, p.H @ xdd[k] + p.a0).tau
        assert np.abs(law.tables[0][k, :, 0] - tau).max() <= ID_TOLERANCE * np.abs(tau).max()


def test_reduced_and_constrained_simulations_agree_over_one_second(case):
    """simulate_reduced and closedloop.simulate (RK4, 1 ms) under the same tracking law: theta and every joint's position within 1e-9 over 1 s."""
    name, mech, q, coords = case
    theta0 = mech.actuator_angles(q)
    law, reference = tracking_law(coords, theta0, 1.0)
    reduced = closedloop.simulate_reduced(coords, theta0, np.zeros(coords.size), law, dt=DT, duration=1.0)
    constrained = closedloop.simulate(mech, q, np.zeros(mech.model.nv), law, dt=DT, duration=1.0, method="rk4")
    theta_gap = np.abs(mech.actuator_angles(reduced.q) - mech.actuator_angles(constrained.q)).max()
    position_gap = np.abs(joint_positions(mech, reduced.q) - joint_positions(mech, constrained.q)).max()
    moved = np.abs(reduced.x - theta0).max()
    print(f"{name}: theta {theta_gap:.2g} rad, joint positions {position_gap:.2g} m apart; moved {moved:.2g} rad; drift {reduced.closure_drift:.2g}")
    assert len(reduced.t) == 1001 and moved > 0.1  # it moves: the agreement is not that of two rests
    assert theta_gap <= AGREEMENT_TOLERANCE and position_gap <= AGREEMENT_TOLERANCE
    assert reduced.closure_drift <= 1e-10
    assert np.abs(reduced.x - reference[::2]).max() <= 1e-6  # the feed-forward is exact: the law tracks


@pytest.mark.parametrize("integrator", ["rk4", "semi_implicit_euler"])
def test_a_batch_equals_its_single_runs(case, rng, integrator):
    """rollout of 3 runs (own starts, own gains) equals simulate_reduced of each alone, to 1e-12."""
    _, mech, q, coords = case
    theta0 = mech.actuator_angles(q)
    law, _ = tracking_law(coords, theta0, 0.1)
    gains = np.array([0.5, 1.0, 2.0])
    batch_law = closedloop.FeedForwardPD(mech, law.t0, law.step, *(t[..., 0] for t in law.tables), law.kp * gains, law.kd * gains)
    X0 = theta0 + 0.01 * rng.normal(size=(3, coords.size))
    XD0 = 0.1 * rng.normal(size=(3, coords.size))
    batch = closedloop.rollout(coords, X0, XD0, batch_law, dt=DT, duration=0.1, integrator=integrator)
    assert batch.completed.all() and batch.x.shape == (3, 101, coords.size)
    for b in range(3):
        single_law = closedloop.FeedForwardPD(mech, law.t0, law.step, *(t[..., 0] for t in law.tables), law.kp * gains[b], law.kd * gains[b])
        single = closedloop.simulate_reduced(coords, X0[b], XD0[b], single_law, dt=DT, duration=0.1, integrator=integrator)
        assert np.abs(single.x - batch.x[b]).max() <= BATCH_TOLERANCE
        assert np.abs(single.x_dot - batch.x_dot[b]).max() <= BATCH_TOLERANCE
        assert np.abs(single.tau - batch.tau[b]).max() <= BATCH_TOLERANCE * max(1.0, np.abs(single.tau).max())


def test_fixed_step_runs_match_an_error_controlled_integration(tmp_path):
    """The five-bar's reduced RK4 and DOPRI5 at 1 ms stay within 1e-6 rad of scipy's DOP853 at rtol 1e-10 over 1 s (measured 1.5e-11)."""
    from scipy.integrate import solve_ivp

    from rrc_rrs_pin.closedloop._reduced import single_terms

    coords, theta0 = five_bar_coordinates(tmp_path)
    mech = coords.mech
    # A smooth law (a table's linear interpolation has kinks that no integrator's order survives):
    # the static gravity torque at theta0, plus PD toward a sinusoid about theta0.
    rest = np.zeros((2, 2))
    gravity = closedloop.FeedForwardPD.tracking(coords, [0.0, 1.0], [theta0, theta0], rest, rest, 0.0, 0.0).tables[0][0, :, 0]
    kp, kd = 400.0, 40.0

    def law(t, q, v):
        return gravity + kp * (theta0 + 0.05 * np.sin(3.0 * t) - q[mech.actuated_q]) - kd * v[mech.actuated_v]

    data, pdata = coords.create_data(), mech.create_data()

    def rate(t, y):
        p = coords.point(data, y[:2], y[2:])
        Mx, b = single_terms(mech.model, pdata, p)
        return np.concatenate([y[2:], np.linalg.solve(Mx, law(t, p.q, p.v) - b)])

    start = theta0 + np.array([0.02, -0.02])  # off the reference, so the PD acts too
    reference = solve_ivp(rate, (0.0, 1.0), np.concatenate([start, [0.0, 0.0]]), method="DOP853", rtol=1e-10, atol=1e-12,
                          t_eval=np.linspace(0.0, 1.0, 1001))
    assert reference.success
    for integrator in ("rk4", "dopri5"):
        run = closedloop.simulate_reduced(coords, start, np.zeros(2), law, dt=DT, duration=1.0, integrator=integrator)
        gap = np.abs(run.x - reference.y[:2].T).max()
        print(f"{integrator}: {gap:.2g} rad from DOP853")
        assert gap <= REFERENCE_TOLERANCE


def five_bar_coordinates(tmp_path):
    builder, yaml, theta, guess = CASES["five_bar"]
    urdf, closures = mechanisms.five_bar().write(tmp_path)
    mech = closedloop.load_mechanism(urdf, closures, visuals=False)
    q_guess = pin.neutral(mech.model)
    for joint, value in guess.items():
        q_guess[mech.joint_index_q(joint)] = value
    return closedloop.ActuatedCoordinates(mech, closedloop.assemble(mech, theta, q_guess).q), np.array(theta)


def test_a_start_at_a_direct_singularity_is_refused(tmp_path):
    """The five-bar with both distal links on one line (the tip free to move across it) is refused before any step, by both simulators."""
    coords, _ = five_bar_coordinates(tmp_path)
    # Elbows at (-0.35, 0.15) and (0.35, 0.15): |E_L E_R| = 0.7 = the two distal links end to end.
    singular = np.array([np.arctan2(0.15, -0.2), np.arctan2(0.15, 0.2)])
    zero = lambda t, q, v: np.zeros(2)  # noqa: E731
    with pytest.raises(closedloop.SingularConfigurationError, match=r"start \(left_motor = 2.49809, right_motor = 0.643501\) is at a direct singularity"):
        closedloop.simulate_reduced(coords, singular, np.zeros(2), zero, dt=DT, duration=0.01)
    law = closedloop.FeedForwardPD(coords.mech, 0.0, 0.01, np.zeros((2, 2)), np.zeros((2, 2)), np.zeros((2, 2)), [0.0, 0.0], 0.0)
    with pytest.raises(closedloop.SingularConfigurationError, match="at a direct singularity"):
        closedloop.rollout(coords, np.stack([singular, singular]), np.zeros((2, 2)), law, dt=DT, duration=0.01)


def test_too_much_work_is_refused_before_allocating(tmp_path):
    """A step count or batch past the work limit fails at once, naming the product, the limit and the keyword."""
    coords, theta = five_bar_coordinates(tmp_path)
    zero = lambda t, q, v: np.zeros(2)  # noqa: E731
    with pytest.raises(closedloop.ParameterError, match=r"= 10000000 x 1 x 14 = 1\.4e\+08 values exceed the work limit of 5e\+07; .* max_values="):
        closedloop.simulate_reduced(coords, theta, np.zeros(2), zero, dt=1e-6, duration=10.0 - 1e-6)
    law = closedloop.FeedForwardPD(coords.mech, 0.0, 0.01, np.zeros((2, 2)), np.zeros((2, 2)), np.zeros((2, 2)), 0.0, 0.0)
    with pytest.raises(closedloop.ParameterError, match=r"1001 x 100 x 10 = 1e\+06 values exceed the work limit of 1e\+05"):
        closedloop.rollout(coords, np.tile(theta, (100, 1)), np.zeros((100, 2)), law, dt=DT, duration=1.0, max_values=100_000)


def test_bad_options_are_one_clear_line(tmp_path):
    coords, theta = five_bar_coordinates(tmp_path)
    zero = lambda t, q, v: np.zeros(2)  # noqa: E731
    with pytest.raises(closedloop.ParameterError, match="integrator 'rk5' is not one of rk4, rk3, midpoint, heun2, explicit_euler, dopri5, semi_implicit_euler"):
        closedloop.simulate_reduced(coords, theta, np.zeros(2), zero, dt=DT, duration=0.1, integrator="rk5")
    with pytest.raises(closedloop.ParameterError, match=r"x0 must be 2 finite values \(left_motor, right_motor\)"):
        closedloop.simulate_reduced(coords, [1.0], np.zeros(2), zero, dt=DT, duration=0.1)
    with pytest.raises(closedloop.ParameterError, match="torque law returned"):
        closedloop.simulate_reduced(coords, theta, np.zeros(2), lambda t, q, v: np.zeros(3), dt=DT, duration=0.1)


def test_the_readme_five_bar_example_runs_as_pasted():
    """The README's reduced five-bar example, run from the repository root, prints 8 errors that fall from the softest to the stiffest pair."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    readme = (root / "README.md").read_text()
    section = readme.index("### Reduced coordinates, batched rollouts and gain studies of your mechanism")
    start = readme.index("```python\n", section) + len("```python\n")
    code = readme[start:readme.index("```\n", start)]
    out = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    errors = np.array(out.stdout.replace("[", " ").replace("]", " ").split(), dtype=float)
    assert len(errors) == 8 and errors[-1] < 0.01 * errors[0]
