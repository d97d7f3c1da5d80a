"""The low-order fixed-step tableaus of closedloop._integrators (midpoint, heun2, rk3) and their use in the simulators.

The independent references: closed-form solutions of a small ODE for the
observed order; the order conditions (Butcher) for the coefficients; the
Python route against the compiled one; and, for the accuracy bound, scipy's
DOP853 at rtol 1e-10 on the reduced ODE, integrated knot to knot of the law's
table (``error_controlled_reference``): FeedForwardPD interpolates its table
linearly, so its torque has a kink at every grid time that an
error-controlled integration must not step across.

Measured (five-bar, tracking law, start 0.02 rad off): the reference is
unchanged at rtol 1e-12, and RK4 at 0.5 ms (steps on the law's 0.5 ms grid)
is 1.6e-12 from it, at 0.25 ms 1e-13 (order 4). At 1 ms a step straddles a
kink, which caps rk3 and rk4 alike near 1e-7 (8.2e-8, 8.3e-8); midpoint and
heun2 (5e-7 to 4e-6) miss 1e-6 on the delta and the leg, so rk3 is the
cheapest scheme within the bound on all five.
"""

import math

import numpy as np
import pytest

from rrc_rrs_pin import closedloop
from rrc_rrs_pin.closedloop._integrators import HEUN2, MIDPOINT, RK3, TABLEAUS, rk_step

from .test_closedloop_reduced import DT, case, five_bar_coordinates, tracking_law  # noqa: F401 (case: the module fixture)

NEW = (MIDPOINT, HEUN2, RK3)
ORDER_SLACK = 0.3  # the measured order within +-0.3 of the nominal one
ROUTE_TOLERANCE = 1e-10  # [rad, rad/s]: compiled against Python over 0.2 s
ACCURACY_BOUND = 1e-6  # [rad]: the acceptance, actuated angles against an error-controlled reference over 1 s
CHEAPEST = "rk3"  # the fewest-stage scheme that meets ACCURACY_BOUND on all five mechanisms (scripts/bench_simulation.py)
START_OFFSET = 0.02  # [rad]: the start's offset from the reference (alternating sign), so that the PD acts


def test_new_tableaus_are_looked_up_by_name():
    for tableau in NEW:
        assert TABLEAUS[tableau.name] is tableau
    from rrc_rrs_pin.closedloop._reduced import INTEGRATORS

    assert {"midpoint", "heun2", "rk3"} <= set(INTEGRATORS) and {"midpoint", "heun2", "rk3"} <= set(closedloop.METHODS)


@pytest.mark.parametrize("tableau", NEW, ids=lambda t: t.name)
def test_order_conditions(tableau):
    """Explicit, row sums of a equal c, and Butcher's conditions up to the nominal order (and not the next one's first)."""
    a, b, c = tableau.a, tableau.b, tableau.c
    assert np.array_equal(a, np.tril(a, -1))
    assert np.allclose(a.sum(axis=1), c, atol=1e-15)
    conditions = {
        1: [b.sum() - 1.0],
        2: [b @ c - 1 / 2],
        3: [b @ c**2 - 1 / 3, b @ a @ c - 1 / 6],
        4: [b @ c**3 - 1 / 4, b @ (c * (a @ c)) - 1 / 8, b @ a @ c**2 - 1 / 12, b @ a @ a @ c - 1 / 24],
    }
    for order in range(1, tableau.order + 1):
        assert np.allclose(conditions[order], 0.0, atol=1e-15), (tableau.name, order)
    assert np.abs(conditions[tableau.order + 1]).max() > 1e-3  # exactly the nominal order
    assert tableau.stages == {"midpoint": 2, "heun2": 2, "rk3": 3}[tableau.name] and not tableau.embedded


def observed_order(tableau) -> float:
    """log2 of the global error ratio at t = 1 between h = 1/40 and 1/80 on y' = cos(t) y (y = exp(sin t)) and the oscillator."""

    def rate(t, y):  # non-autonomous, so that c matters: (y0' = cos t y0, y1' = y2, y2' = -y1)
        return np.array([math.cos(t) * y[0], y[2], -y[1]])

    def exact(t):
        return np.array([math.exp(math.sin(t)), math.sin(t), math.cos(t)])

    errors = []
    for steps in (40, 80):
        h, y = 1.0 / steps, exact(0.0)
        for k in range(steps):
            y = rk_step(tableau, rate, k * h, y, h).y
        errors.append(np.abs(y - exact(1.0)).max())
    return math.log2(errors[0] / errors[1])


@pytest.mark.parametrize("tableau", NEW, ids=lambda t: t.name)
def test_observed_convergence_order(tableau):
    order = observed_order(tableau)
    print(f"{tableau.name}: observed order {order:.3f} (nominal {tableau.order})")
    assert abs(order - tableau.order) <= ORDER_SLACK


def off_reference_start(theta0):
    """theta0 offset by +-START_OFFSET (alternating), the rates zero: the PD acts from the first step."""
    return theta0 + START_OFFSET * (-1.0) ** np.arange(len(theta0)), np.zeros(len(theta0))


@pytest.mark.parametrize("integrator", [t.name for t in NEW])
def test_compiled_and_python_routes_agree_on_the_five_bar(tmp_path, integrator):
    coords, theta0 = five_bar_coordinates(tmp_path)
    law, _ = tracking_law(coords, theta0, 0.2)
    x0, xd0 = off_reference_start(theta0)
    runs = {
        compiled: closedloop.simulate_reduced(coords, x0, xd0, law, dt=DT, duration=0.2, integrator=integrator, compiled=compiled)
        for compiled in (True, False)
    }
    assert len(runs[True].t) == 201 and np.abs(runs[True].x - x0).max() > 1e-3  # it moves
    assert np.abs(runs[True].x - runs[False].x).max() <= ROUTE_TOLERANCE
    assert np.abs(runs[True].x_dot - runs[False].x_dot).max() <= ROUTE_TOLERANCE


def error_controlled_reference(coords, law, x0, x_dot0, dt, duration, rtol=1e-10, atol=1e-12):
    """x on the grid k dt of the reduced ODE under a FeedForwardPD ``law``, by DOP853 from grid time to grid time.

    Every interval between consecutive law grid times and output times is one
    solve_ivp call, so that no step crosses a kink of the law's linear
    interpolation. The rate is the reduced dynamics (H^T M H) x_ddot =
    (S H)^T tau - H^T rnea(q, v, a0), as simulate_reduced's Python route
    forms it, with tau = law.actuators(t, S q, S H x_dot).
    """
    from scipy.integrate import solve_ivp

    from rrc_rrs_pin.closedloop._reduced import single_terms

    mech, n = coords.mech, coords.size
    data, pdata = coords.create_data(), mech.create_data()

    def rate(t, y):
        p = coords.point(data, y[:n], y[n:])
        SH = coords.actuation(p.H)
        Mx, b = single_terms(mech.model, pdata, p)
        tau = law.actuators(t, p.q[mech.actuated_q], SH @ y[n:])
        return np.concatenate([y[n:], np.linalg.solve(Mx, SH.T @ tau - b)])

    steps = int(round(duration / dt))
    outputs = dt * np.arange(steps + 1)
    knots = law.t0 + law.step * np.arange(int(math.floor((duration - law.t0) / law.step)) + 1)
    times = np.unique(np.round(np.concatenate([outputs, knots[(knots > 0) & (knots < duration)]]), 12))
    y, X = np.concatenate([x0, x_dot0]), [np.asarray(x0, dtype=float)]
    for t_start, t_end in zip(times[:-1], times[1:]):
        solution = solve_ivp(rate, (t_start, t_end), y, method="DOP853", rtol=rtol, atol=atol)
        if not solution.success:
            raise RuntimeError(f"DOP853 failed on [{t_start}, {t_end}]: {solution.message}")
        y = solution.y[:, -1]
        if np.isclose(t_end / dt, round(t_end / dt), rtol=0.0, atol=1e-6):
            X.append(y[:n].copy())
    X = np.array(X)
    assert X.shape == (steps + 1, n)
    return X


def test_the_cheapest_scheme_meets_the_accuracy_bound_on_every_mechanism(case):
    """CHEAPEST at 1 ms under the tracking law, from off the reference: within 1e-6 rad of the error-controlled reference over 1 s."""
    name, mech, q, coords = case
    theta0 = mech.actuator_angles(q)
    law, _ = tracking_law(coords, theta0, 1.0)
    x0, xd0 = off_reference_start(theta0)
    reference = error_controlled_reference(coords, law, x0, xd0, DT, 1.0)
    run = closedloop.simulate_reduced(coords, x0, xd0, law, dt=DT, duration=1.0, integrator=CHEAPEST)
    gap = np.abs(run.x - reference).max()
    print(f"{name}: {CHEAPEST} {gap:.2g} rad from DOP853 (knot to knot)")
    assert np.abs(run.x - x0).max() > 0.05  # it moves
    assert gap <= ACCURACY_BOUND


def test_unknown_names_are_refused_with_the_new_ones_listed(tmp_path):
    coords, theta0 = five_bar_coordinates(tmp_path)
    law, _ = tracking_law(coords, theta0, 0.01)
    with pytest.raises(closedloop.ParameterError, match=r"integrator 'rk2' is not one of .*rk3, midpoint, heun2"):
        closedloop.simulate_reduced(coords, theta0, np.zeros(2), law, dt=DT, duration=0.01, integrator="rk2")
    with pytest.raises(closedloop.ParameterError, match=r"integrator 'rk2' is not one of .*rk3, midpoint, heun2"):
        closedloop.rollout(coords, theta0[None], np.zeros((1, 2)), law, dt=DT, duration=0.01, integrator="rk2")
    with pytest.raises(closedloop.ParameterError, match=r"method 'rk2' is not one of .*rk3, midpoint, heun2"):
        closedloop.simulate(coords.mech, coords.configuration(theta0), np.zeros(coords.mech.model.nv), law, dt=DT, duration=0.01, method="rk2")


@pytest.mark.parametrize("integrator", [t.name for t in NEW])
def test_the_constrained_simulator_and_rollout_take_the_new_tableaus(tmp_path, integrator):
    """closedloop.simulate (tree state, lcaba, projection) and rollout with each new method follow simulate_reduced's run."""
    coords, theta0 = five_bar_coordinates(tmp_path)
    mech = coords.mech
    law, _ = tracking_law(coords, theta0, 0.2)
    x0, xd0 = off_reference_start(theta0)
    reduced = closedloop.simulate_reduced(coords, x0, xd0, law, dt=DT, duration=0.2, integrator=integrator)
    batch = closedloop.rollout(coords, x0[None], xd0[None], law, dt=DT, duration=0.2, integrator=integrator)
    assert np.abs(batch.x[0] - reduced.x).max() <= 1e-12
    constrained = closedloop.simulate(mech, coords.configuration(x0), np.zeros(mech.model.nv), law, dt=DT, duration=0.2, method=integrator)
    assert constrained.method == integrator
    gap = np.abs(mech.actuator_angles(constrained.q) - reduced.x).max()
    print(f"{integrator}: constrained {gap:.2g} rad from reduced over 0.2 s")
    assert gap <= ACCURACY_BOUND  # two discretisations of one ODE, each within its own error
