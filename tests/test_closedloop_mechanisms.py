"""The generic layer on five generated mechanisms, against MuJoCo's own dynamics closed by an exact KKT solve.

The mechanisms (tests/models/mechanisms.py): a planar four-bar, a heavy
planar five-bar closed by a 3D point, a delta with ball-jointed rods (six
internal spin modes), a leg with a closed ankle linkage, and a spatial RSSR
whose rod is cut by a weld, loaded from a Gepetto-style robot.yaml.
"""

import numpy as np
import pinocchio as pin
import pytest

from rrc_rrs_pin import closedloop

from .models import mechanisms
from .models.mujoco_reference import MujocoReference

ASSEMBLY_TOLERANCE = 1e-10  # [m, rad]: the acceptance bound on the closure residual
MUJOCO_TOLERANCE = 1e-6  # relative: the acceptance bound; measured 1e-11 to 1e-14
FD_ID_TOLERANCE = 1e-6  # relative: the acceptance bound; measured 1e-7 (RSSR) to 1e-12
DRIFT_TOLERANCE = 1e-8  # [m, rad]: the acceptance bound on closure drift over 1 s
ENERGY_TOLERANCE = 1e-3  # of the peak kinetic energy: the acceptance bound; measured 1e-5 or better

CASES = {
    # name: (builder, robot.yaml?, theta to assemble at, q_guess entries by joint name)
    "four_bar": (mechanisms.four_bar, False, [0.7], {"coupler_joint": -0.7, "rocker_joint": 1.2}),
    "five_bar": (mechanisms.five_bar, False, [1.9, 1.2], {"left_elbow": -1.3, "right_elbow": 1.3}),
    "delta": (mechanisms.delta, False, [1.1, 1.3, 1.2], {}),
    "leg": (mechanisms.leg, False, [0.3, -0.6, 0.2, -0.1], {}),
    "rssr_yaml": (mechanisms.rssr, True, [0.4], {}),
}
INTERNAL_MODES = {"four_bar": 0, "five_bar": 0, "delta": 6, "leg": 2, "rssr_yaml": 1}
"""Free spins of ball-jointed rods: one per rod (the RSSR's welded halves spin as one)."""


@pytest.fixture(scope="module", params=list(CASES))
def case(request, tmp_path_factory):
    """(name, spec, mechanism, assembled q) for each generated mechanism, loaded from files."""
    builder, yaml, theta, guess = CASES[request.param]
    spec = builder()
    urdf, closures = spec.write(tmp_path_factory.mktemp(request.param), yaml=yaml)
    mech = closedloop.load_mechanism(urdf, closures, visuals=False)
    q_guess = pin.neutral(mech.model)
    for joint, value in guess.items():
        q_guess[mech.joint_index_q(joint)] = value
    assembly = closedloop.assemble(mech, theta, q_guess)
    return request.param, spec, mech, assembly


def _states(mech, q, rng, count=3):
    """Consistent (v, tau) pairs at q: random actuator rates plus random internal-mode spins."""
    data = mech.create_data()
    N = closedloop.internal_modes(mech, closedloop.closure_jacobian(mech, data, q))
    na = len(mech.actuated)
    for _ in range(count):
        v = closedloop.consistent_velocity(mech, data, q, rng.normal(size=na)) + N @ rng.normal(size=N.shape[1])
        yield v, rng.normal(size=na)


def test_assembly_closes_every_loop_at_theta(case):
    """The assembly's closure residual is <= 1e-10 and the actuated joints sit at theta."""
    name, _, mech, assembly = case
    theta = CASES[name][2]
    residual = np.linalg.norm(closedloop.closure_residual(mech, mech.create_data(), assembly.q))
    print(f"{name}: assembly residual {residual:.2g} in {assembly.iterations} Newton steps")
    assert residual <= ASSEMBLY_TOLERANCE and assembly.residual <= ASSEMBLY_TOLERANCE
    assert np.array_equal(mech.actuator_angles(assembly.q), theta)
    assert assembly.iterations > 0  # the guess was not already assembled


def test_mobility_report_names_the_internal_modes(case):
    """Mobility = actuated + internal modes, each mode named by the ball joints it turns."""
    name, _, mech, assembly = case
    report = closedloop.mobility_report(mech, assembly.q)
    assert len(report.internal) == INTERNAL_MODES[name]
    assert report.mobility == len(mech.actuated) + len(report.internal)
    for joints in report.internal:
        assert all(mech.model.joints[mech.model.getJointId(j)].shortname() == "JointModelSpherical" for j in joints), joints


def test_forward_dynamics_agrees_with_mujoco(case, rng):
    """forward_dynamics' a equals MuJoCo's M, bias and site Jacobians closed by an exact KKT solve."""
    name, spec, mech, assembly = case
    reference = MujocoReference(spec, mech.model)
    worst = 0.0
    for v, tau in _states(mech, assembly.q, rng):
        a = closedloop.forward_dynamics(mech, assembly.q, v, tau).a
        a_mj = reference.forward(assembly.q, v, tau)
        worst = max(worst, np.abs(a - a_mj).max() / np.abs(a_mj).max())
    print(f"{name}: forward dynamics vs MuJoCo KKT, relative {worst:.2g}")
    assert worst < MUJOCO_TOLERANCE


def test_inverse_dynamics_agrees_with_mujoco_and_inverts_forward_dynamics(case, rng):
    """ID(FD(tau)) = tau, and ID's tau equals MuJoCo's least-squares S^T tau + J^T lam = M a + bias."""
    name, spec, mech, assembly = case
    reference = MujocoReference(spec, mech.model)
    worst_mj = worst_round = 0.0
    for v, tau in _states(mech, assembly.q, rng):
        a = closedloop.forward_dynamics(mech, assembly.q, v, tau).a
        inverse = closedloop.inverse_dynamics(mech, assembly.q, v, a)
        tau_mj = reference.inverse(assembly.q, v, a)
        worst_round = max(worst_round, np.abs(inverse.tau - tau).max() / np.abs(tau).max())
        worst_mj = max(worst_mj, np.abs(inverse.tau - tau_mj).max() / np.abs(tau_mj).max())
    print(f"{name}: ID(FD(tau)) relative {worst_round:.2g}; ID vs MuJoCo relative {worst_mj:.2g}")
    assert worst_round < FD_ID_TOLERANCE
    assert worst_mj < MUJOCO_TOLERANCE


def test_forward_dynamics_of_inverse_dynamics_returns_a(case, rng):
    """FD(ID(a)) = a for a consistent a built from random actuator accelerations."""
    name, _, mech, assembly = case
    data = mech.create_data()
    worst = 0.0
    for v, _ in _states(mech, assembly.q, rng):
        a = closedloop.consistent_acceleration(mech, data, assembly.q, v, rng.normal(0, 5.0, len(mech.actuated)))
        inverse = closedloop.inverse_dynamics(mech, assembly.q, v, a)
        assert inverse.internal_modes == INTERNAL_MODES[name]
        again = closedloop.forward_dynamics(mech, assembly.q, v, inverse.tau).a
        worst = max(worst, np.abs(again - inverse.a).max() / np.abs(inverse.a).max())
        # Only the internal modes' share of a may change: the actuators' is the caller's.
        assert np.allclose(inverse.a[mech.actuated_v], a[mech.actuated_v], rtol=0, atol=1e-12)
    print(f"{name}: FD(ID(a)) relative {worst:.2g}")
    assert worst < FD_ID_TOLERANCE


def test_one_second_passive_swing_holds_the_loops_and_conserves_energy(case):
    """1 s from rest at dt = 1 ms, tau = 0: no error, drift <= 1e-8, |E - E0| <= 1e-3 of the peak kinetic energy."""
    name, _, mech, assembly = case
    nv, na = mech.model.nv, len(mech.actuated)
    sim = closedloop.simulate(mech, assembly.q, np.zeros(nv), lambda t, q, v: np.zeros(na), dt=1e-3, duration=1.0)
    energy = closedloop.mechanical_energy(mech, sim.q, sim.v)
    kinetic = energy - closedloop.mechanical_energy(mech, sim.q, np.zeros_like(sim.v))
    error = np.abs(energy - energy[0]).max() / kinetic.max()
    print(f"{name}: drift {sim.closure_drift:.2g}, energy error {error:.2g} of the peak kinetic energy {kinetic.max():.3g} J")
    assert len(sim.t) == 1001 and sim.t[-1] == pytest.approx(1.0)
    assert kinetic.max() > 0.1  # it swings: the check is not trivially at rest
    assert sim.closure_drift <= DRIFT_TOLERANCE
    assert error <= ENERGY_TOLERANCE
