"""The API refuses what it cannot compute: a state off the closures, an assembly looser than 1e-10, oversize
requests (before any allocation), and malformed inputs, each with one ParameterError line naming the value."""

from __future__ import annotations

import resource
from pathlib import Path

import numpy as np
import pytest

from rrc_rrs_pin import closedloop
from rrc_rrs_pin._checks import check_work, listen_address, whole_number
from rrc_rrs_pin.errors import ClosedLoopError, ParameterError
from rrc_rrs_pin.rrc_rrs.config import RunConfig, load_config
from rrc_rrs_pin.rrc_rrs.trajectory import PeriodicScreening, sample_times
from rrc_rrs_pin.tomlfile import read_toml

ROOT = Path(__file__).resolve().parent.parent
FIVE_BAR = (ROOT / "examples/five_bar/five_bar.urdf", ROOT / "examples/five_bar/five_bar.closures.toml")


@pytest.fixture(scope="module")
def five_bar():
    """The README's five-bar, assembled at (110, 70) deg, with a consistent velocity and acceleration."""
    mech = closedloop.load_mechanism(*FIVE_BAR)
    guess = np.zeros(mech.model.nq)
    guess[mech.joint_index_q("left_elbow")], guess[mech.joint_index_q("right_elbow")] = -1.3, 1.3
    q = closedloop.assemble(mech, np.radians([110, 70]), guess).q
    data = mech.create_data()
    v = closedloop.consistent_velocity(mech, data, q, [1.0, -0.5])
    a = closedloop.consistent_acceleration(mech, data, q, v, [3.0, 0.0])
    return mech, q, v, a


def _off_closures(mech, q, distance: float) -> np.ndarray:
    """q with one passive joint moved by ``distance`` [rad]: the residual is then of that order."""
    off = q.copy()
    off[mech.joint_index_q("left_elbow")] += distance
    return off


def test_a_consistent_state_passes_and_its_dynamics_agree(five_bar):
    """The guard lets the toolkit's own states through: forward dynamics of the inverse's torques returns a."""
    mech, q, v, a = five_bar
    closedloop.require_consistent_state(mech, q, v)
    tau = closedloop.inverse_dynamics(mech, q, v, a).tau
    assert np.allclose(closedloop.forward_dynamics(mech, q, v, tau).a, a, atol=1e-6)


@pytest.mark.parametrize("function", ["inverse_dynamics", "forward_dynamics"])
def test_dynamics_refuse_a_q_off_the_closures(five_bar, function):
    """0.3 rad off: the error names the function, the residual, the tolerance and assemble."""
    mech, q, v, a = five_bar
    off = _off_closures(mech, q, 0.3)
    residual = float(np.abs(closedloop.closure_residual(mech, mech.create_data(), off)).max())
    assert residual > 1e-2  # an independent look at how far off it is
    third = a if function == "inverse_dynamics" else np.zeros(2)
    with pytest.raises(ParameterError) as error:
        getattr(closedloop, function)(mech, off, v, third)
    message = str(error.value)
    assert f"{function}: q is off the closures" in message and f"{residual:.3g}" in message
    assert "closedloop.assemble" in message and "\n" not in message


def test_forward_dynamics_refuses_a_v_that_breaks_the_closures(five_bar):
    """|J v| of order 1: the error names it and consistent_velocity."""
    mech, q, v, _ = five_bar
    bad = v + 0.77 * np.eye(mech.model.nv)[mech.passive_v[0]]
    broken = float(np.abs(closedloop.closure_jacobian(mech, mech.create_data(), q) @ bad).max())
    assert broken > 0.1
    with pytest.raises(ParameterError, match=r"forward_dynamics: v breaks the closures: \|J v\| = .*consistent_velocity"):
        closedloop.forward_dynamics(mech, q, bad, np.zeros(2))


def test_the_guard_states_its_tolerance_and_names_the_sample(five_bar):
    """Just inside the tolerance passes; just outside fails, naming the sample of a stack."""
    mech, q, _, _ = five_bar
    tol = closedloop.STATE_TOLERANCE
    closedloop.require_consistent_state(mech, _off_closures(mech, q, 1e-3 * tol))
    with pytest.raises(ParameterError, match="at sample 1"):
        closedloop.require_consistent_state(mech, np.stack([q, _off_closures(mech, q, 100 * tol)]))


@pytest.mark.parametrize("tol", [1e-9, 1e-3, 0.0, -1.0, "1e-12"])
def test_assemble_refuses_a_tolerance_looser_than_1e_10(five_bar, tol):
    """An 'assembly' at 1e-3 is no assembly: the limit is stated, and project_configuration is pointed to."""
    mech = five_bar[0]
    with pytest.raises(ParameterError, match=r"must be in \(0, 1e-10\].*project_configuration"):
        closedloop.assemble(mech, np.radians([110, 70]), tol=tol)


@pytest.mark.parametrize("theta", [["a", "b"], [1.0], None])
def test_assemble_refuses_malformed_angles(five_bar, theta):
    """String angles, the wrong count or None: a ParameterError naming the actuators, not a TypeError."""
    with pytest.raises(ParameterError, match="left_motor"):
        closedloop.assemble(five_bar[0], theta)


def _peak_rss_kb() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def test_sample_times_refuses_terabytes_before_allocating():
    """10**12 samples is one line, and memory does not grow (the array is never created)."""
    before = _peak_rss_kb()
    with pytest.raises(ParameterError, match=r"above the limit of 2e\+07; ask for the grid in chunks"):
        sample_times(1.0, 10**12)
    assert _peak_rss_kb() - before < 100_000
    chunk = sample_times(1.0, 10**12, start=10, stop=13)  # a chunk of the same grid is fine
    assert np.array_equal(chunk, np.arange(10, 13) * (1.0 / (10**12 - 1)))


def test_check_work_names_the_size_the_limit_and_the_way_out():
    """NaN and inf are refused too; a size within the limit comes back as an int."""
    assert check_work(2.5, 10, "the thing", "raise it") == 3
    for size in (11, float("nan"), float("inf")):
        with pytest.raises(ParameterError, match="the thing is .*, above the limit of 10; raise it"):
            check_work(size, 10, "the thing", "raise it")
    with pytest.raises(ParameterError, match="must be a number"):
        check_work("many", 10, "the thing", "raise it")


def test_integer_fields_have_a_digit_limit():
    """A 5,000-digit integer is refused without converting it to text (Python's own limit would raise)."""
    assert whole_number(10**18, "n") == 10**18
    with pytest.raises(ParameterError, match="more than the 19 digits"):
        whole_number(10**5000, "n")


@pytest.mark.parametrize("host", ["224.0.0.1", "239.255.255.250", "255.255.255.255", "ff02::1", "fe80::1", "240.0.0.1"])
def test_listen_address_refuses_non_unicast(host):
    with pytest.raises(ParameterError, match="not one a page can listen on"):
        listen_address(host, "--host")


@pytest.mark.parametrize("host", ["127.0.0.1", "0.0.0.0", "::1", "::", "10.1.2.3"])
def test_listen_address_accepts_unicast_and_wildcards(host):
    assert listen_address(host) == host


def test_a_periodic_ramp_shorter_than_the_sampling_is_refused():
    """The motion would jump from rest between two samples: the ramp counts as the shortest time scale."""
    trajectory = PeriodicScreening(ramp=1e-4)
    assert trajectory.shortest_period == 1e-4
    with pytest.raises(ParameterError, match="samples per period of 0.0001 s"):
        RunConfig(trajectory=trajectory)
    RunConfig(trajectory=PeriodicScreening(), samples=2001)  # the default ramp of 0.5 s is resolved


@pytest.mark.parametrize(
    "path, words",
    [
        (123, "must be a str or a path, got 123"),
        ("/dev/zero", "is not a regular file"),
        (ROOT, "Is a directory"),
    ],
)
def test_config_paths_that_are_no_file_are_one_line(path, words):
    with pytest.raises(ParameterError, match=words):
        load_config(path)


def test_deeply_nested_and_binary_toml_are_parameter_errors(tmp_path):
    """RecursionError and UnicodeDecodeError never escape the reader."""
    deep = tmp_path / "deep.toml"
    deep.write_text("x = " + "[" * 100_000 + "]" * 100_000 + "\n")
    binary = tmp_path / "binary.toml"
    binary.write_bytes(bytes(range(256)))
    for path in (deep, binary):
        with pytest.raises(ParameterError):
            read_toml(path, "config")
    assert issubclass(ParameterError, ClosedLoopError)


def test_a_leg_touching_full_stretch_exactly_between_two_samples_is_caught():
    """Leg 1's reach r(t) = L - (t - tc)^2 with tc halfway between samples: the two samples around it are
    equal, the parabola's vertex is 0 up to rounding (+7e-18), and the touch is named all the same."""
    from rrc_rrs_pin.errors import SingularMotionError
    from rrc_rrs_pin.rrc_rrs.parameters import Parameters
    from rrc_rrs_pin.rrc_rrs.singularity import MotionTracker, indicators

    p = Parameters()
    reach = p.l11 + p.l12
    direction = np.arcsin(0.24 / reach)
    t = np.arange(21) * 0.01
    r = reach - (t - 0.105) ** 2
    pose = np.column_stack([r * np.cos(direction) - (p.b3 - p.b1), r * np.sin(direction), np.zeros_like(t)])
    margin = indicators(p, pose).reach_margin[:, 0]
    assert margin.min() > 2e-5 and margin[10] == margin[11]  # no sample is near it: only between samples
    with pytest.raises(SingularMotionError, match="leg 1 between t = 0.09 s and 0.11 s: its reach margin touches zero"):
        MotionTracker(p).update(t, pose)
