"""Singularities as events: the heavy five-bar's passive swing through its direct singularities.

The reference: SciPy DOP853 (rtol 1e-11) on MuJoCo's exact KKT ODE, and the
closed-form event sin(psi) = 0 of two aligned distal links
(tests/models/heavy_five_bar.py), located by SciPy's own event root finder.
"""

import numpy as np
import pinocchio as pin
import pytest

from rrc_rrs_pin import closedloop
from rrc_rrs_pin.closedloop import SimulationError, SingularityError

from .models.heavy_five_bar import ELBOW_GUESS, THETA0, alignment_sine, heavy_five_bar
from .models.mujoco_reference import MujocoReference
from .models.reference_ode import ReferenceMotion

EVENT_TIME_TOLERANCE = 1e-3  # [s]: the acceptance bound; measured about 1e-6
PATH_TOLERANCE = 1e-6  # [rad]: the acceptance bound, as for the smooth swings
DURATION = 1.0  # [s]


@pytest.fixture(scope="module")
def heavy(tmp_path_factory):
    """(mechanism, q0, reference motion, the reference's singular times)."""
    spec = heavy_five_bar()
    urdf, closures = spec.write(tmp_path_factory.mktemp("heavy_five_bar"))
    mech = closedloop.load_mechanism(urdf, closures, visuals=False)
    q_guess = pin.neutral(mech.model)
    for joint, value in ELBOW_GUESS.items():
        q_guess[mech.joint_index_q(joint)] = value
    q0 = closedloop.assemble(mech, THETA0, q_guess).q
    index_q = {name: mech.joint_index_q(name) for name in ("left_motor", "left_elbow", "right_motor", "right_elbow")}
    reference = ReferenceMotion(
        MujocoReference(spec, mech.model), mech.model, q0, np.zeros(4), DURATION,
        events=[lambda t, y: alignment_sine(index_q, y[: mech.model.nq])],
    )  # fmt: skip
    times = reference.solution.t_events[0]
    assert len(times) >= 2  # the swing does pass its singularities
    return mech, q0, reference, times


def _zero(t, q, v):
    return np.zeros(2)


def test_stop_names_the_direct_singularity_at_its_time_and_keeps_the_motion(heavy):
    """on_singularity="stop": SimulationError naming a direct singularity, the elbows, within 1 ms of sin(psi) = 0."""
    mech, q0, reference, times = heavy
    with pytest.raises(SimulationError, match=r"direct singularity at t = .* s: the passive Jacobian .* along left_elbow, right_elbow") as error:
        closedloop.simulate(mech, q0, np.zeros(4), _zero, dt=1e-3, duration=DURATION, on_singularity="stop")
    event = error.value.cause.event
    assert isinstance(error.value.cause, SingularityError)
    print(f"stopped at {event.time:.7f} s (reference {times[0]:.7f} s), singular value {event.singular_value:.2g}")
    assert abs(event.time - times[0]) < EVENT_TIME_TOLERANCE
    assert event.singular_value < 1e-3
    partial = error.value.partial
    assert partial.t[-1] <= event.time and len(partial.t) == int(event.time / 1e-3) + 1
    assert np.abs(pin.difference(mech.model, reference.state(partial.t[-1])[0], partial.q[-1])).max() < PATH_TOLERANCE


def test_continue_goes_through_every_singularity_with_the_same_accuracy(heavy):
    """on_singularity="continue": every crossing is recorded within 1 ms, and the path stays within 1e-6 rad."""
    mech, q0, reference, times = heavy
    sim = closedloop.simulate(mech, q0, np.zeros(4), _zero, dt=1e-3, duration=DURATION)
    found = np.array([e.time for e in sim.events if e.kind == "direct"])
    path = max(float(np.abs(pin.difference(mech.model, reference.state(t)[0], q)).max()) for t, q in zip(sim.t, sim.q))
    print(f"events {found.round(6)} vs reference {times.round(6)}; path {path:.2g} rad, {sim.steps} steps, {sim.rejected} rejected")
    assert len(found) == len(times)
    assert np.abs(found - times).max() < EVENT_TIME_TOLERANCE
    assert path < PATH_TOLERANCE
    assert sim.closure_drift <= 1e-8
