"""Floating bases: a biped of closed-loop legs in free fall, and the wrench that holds its base.

Independent routes: in free flight only gravity acts from outside, so the
centre of mass must follow c0 + vc0 t + g t^2 / 2 whatever the legs do
(Newton's second law for the whole system); a base held still with the legs
at rest needs the total weight m g, applied along the line through the
centre of mass (closed forms).
"""

import numpy as np
import pinocchio as pin
import pytest

from rrc_rrs_pin import closedloop
from rrc_rrs_pin.closedloop import ParameterError

from .models import floating, mjcf_models

DRIFT_TOLERANCE = 1e-8
"""Closure drift allowed over the 0.5 s fall [m, rad] (issue 17's acceptance)."""

COM_TOLERANCE = 1e-9
"""Distance of the centre of mass from the free-fall parabola [m] (acceptance)."""

WRENCH_TOLERANCE = 1e-9
"""Agreement of the base wrench with the weight, relative to m g [-]."""

THETA = np.array([0.2, -0.4, 0.1, -0.1, -0.1, 0.3, 0.0, 0.05])
BASE_POSE = pin.SE3(pin.exp3(np.array([0.1, -0.2, 0.3])), np.array([0.1, 0.0, 1.0]))


@pytest.fixture(scope="module")
def biped(tmp_path_factory):
    urdf, closures = floating.write_biped(tmp_path_factory.mktemp("biped"))
    return closedloop.load_mechanism(urdf, closures, visuals=False, root="free_flyer")


@pytest.fixture(scope="module")
def digit():
    """Gepetto's digit_like_2legs (example-parallel-robots), on a free-flyer root."""
    folder = floating.GEPETTO_DIGIT_2LEGS
    return closedloop.load_mechanism(folder / "robot.urdf", folder / "robot.yaml", visuals=False, root="free_flyer")


def test_a_floating_joint_does_not_load_silently(tmp_path):
    """A URDF floating joint that no closure ties is a base: without root='free_flyer' it is one clear error."""
    urdf, closures = floating.write_biped(tmp_path)
    with pytest.raises(ParameterError, match=r"joint 'torso_free' is a free-flyer that no closure ties to the rest: a floating base") as error:
        closedloop.load_mechanism(urdf, closures, visuals=False)
    assert "\n" not in str(error.value)


def test_fixed_base_routes_refuse_a_floating_base(biped):
    """assemble, consistent_velocity, inverse_dynamics and mobility_report need the base prescribed: one line each."""
    q = closedloop.assemble_floating(biped, THETA, BASE_POSE).q
    data = biped.create_data()
    with pytest.raises(ParameterError, match="assemble_floating"):
        closedloop.assemble(biped, THETA)
    for route in (
        lambda: closedloop.consistent_velocity(biped, data, q, np.zeros(8)),
        lambda: closedloop.inverse_dynamics(biped, q, np.zeros(biped.model.nv), np.zeros(biped.model.nv)),
        lambda: closedloop.mobility_report(biped, q),
    ):
        with pytest.raises(ParameterError, match="'torso_free' is a floating base: its 6 motions are neither actuated nor internal modes"):
            route()


def test_assembly_holds_the_given_base_pose(biped):
    """assemble_floating closes every loop and leaves the base exactly where it was put."""
    asm = closedloop.assemble_floating(biped, THETA, BASE_POSE)
    assert asm.residual < 1e-12
    data = biped.create_data()
    pin.forwardKinematics(biped.model, data, asm.q)
    base = biped.model.getJointId("torso_free")
    assert data.oMi[base].isApprox(BASE_POSE, 1e-15)
    assert np.abs(asm.q[biped.actuated_q] - THETA).max() == 0.0


def test_mobility_counts_the_base_apart(biped):
    """With the base prescribed: 30 velocities, 12 independent rows, mobility 18 = 8 actuators + 6 base + 4 rod spins."""
    q = closedloop.assemble_floating(biped, THETA, BASE_POSE).q
    report = closedloop.mobility_report(closedloop.base_prescribed(biped), q)
    assert (report.nv, report.rows, report.rank, report.mobility) == (30, 12, 12, 18)
    assert len(report.actuated) == 14 and len(report.internal) == 4
    assert all(len(mode) == 1 and mode[0].endswith("_rod_top") for mode in report.internal)


def _fall(mech, q0, v0, duration=0.5):
    sim = closedloop.simulate(mech, q0, v0, lambda t, q, v: np.zeros(len(mech.actuated)), dt=1e-3, duration=duration)
    data = mech.create_data()
    c0 = pin.centerOfMass(mech.model, data, q0, v0).copy()
    vc0 = data.vcom[0].copy()
    g = mech.model.gravity.linear
    off = max(np.abs(pin.centerOfMass(mech.model, data, q) - (c0 + vc0 * t + 0.5 * g * t**2)).max() for q, t in zip(sim.q, sim.t))
    drop = float(c0[2] - pin.centerOfMass(mech.model, data, sim.q[-1])[2])
    return sim, off, drop


def test_biped_falls_freely_with_its_legs_flailing(biped, rng):
    """0.5 s of free flight from a tumbling, kicking start: closure drift <= 1e-8, the COM on its parabola to 1e-9 m."""
    q0 = closedloop.assemble_floating(biped, THETA, BASE_POSE).q
    view = closedloop.base_prescribed(biped)
    v0 = closedloop.consistent_velocity(view, biped.create_data(), q0, np.r_[rng.normal(size=8), rng.normal(size=6)])
    sim, off, drop = _fall(biped, q0, v0)
    spread = float(np.ptp(sim.q[:, biped.actuated_q], axis=0).max())
    print(f"biped: drift {sim.closure_drift:.1e}, COM off the parabola by {off:.1e} m, legs swing {spread:.2f} rad")
    assert sim.closure_drift <= DRIFT_TOLERANCE
    assert off < COM_TOLERANCE
    assert spread > 0.1  # the legs do move: the test is not a rigid body's


def test_held_base_needs_the_weight(biped):
    """Base held still, legs at rest: the base wrench is m g up, through the centre of mass (any base pose)."""
    q = closedloop.assemble_floating(biped, THETA, BASE_POSE).q
    zero = np.zeros(biped.model.nv)
    result = closedloop.floating_inverse_dynamics(biped, q, zero, zero)
    data = biped.create_data()
    com = pin.centerOfMass(biped.model, data, q)
    weight = sum(inertia.mass for inertia in biped.model.inertias) * -biped.model.gravity.linear
    R, p = BASE_POSE.rotation, BASE_POSE.translation
    force, moment = R @ result.base_wrench[:3], R @ result.base_wrench[3:]  # to world axes
    scale = np.linalg.norm(weight)
    assert np.abs(force - weight).max() < WRENCH_TOLERANCE * scale
    assert np.abs(moment - np.cross(com - p, weight)).max() < WRENCH_TOLERANCE * scale
    # The actuators hold the legs' own weight: the same torques as the fixed-base route would give.
    assert result.tau.shape == (8,) and np.abs(result.tau).max() > 0.1


def test_gepetto_digit_like_2legs_loads_falls_and_weighs(digit, rng):
    """Gepetto's 2-leg Digit-like model: loads with root='free_flyer', assembles, falls on the parabola, weighs m g."""
    assert digit.base_joint == "root_joint" and (digit.model.nq, digit.model.nv) == (61, 54)
    na = len(digit.actuated)
    q0 = closedloop.assemble_floating(digit, np.zeros(na), pin.SE3.Identity()).q
    view = closedloop.base_prescribed(digit)
    report = closedloop.mobility_report(view, q0)
    assert (report.rows, report.rank, report.mobility, report.internal) == (36, 36, 18, ())  # 12 motors + 6 base
    v0 = closedloop.consistent_velocity(view, digit.create_data(), q0, np.r_[0.5 * rng.normal(size=na), rng.normal(size=6)])
    sim, off, _ = _fall(digit, q0, v0)
    print(f"digit_like_2legs: {report}; drift {sim.closure_drift:.1e}, COM off the parabola by {off:.1e} m")
    assert sim.closure_drift <= DRIFT_TOLERANCE and off < COM_TOLERANCE
    zero = np.zeros(digit.model.nv)
    wrench = closedloop.floating_inverse_dynamics(digit, q0, zero, zero).base_wrench
    weight = sum(inertia.mass for inertia in digit.model.inertias) * 9.81
    assert np.abs(wrench[:3] - [0.0, 0.0, weight]).max() < WRENCH_TOLERANCE * weight


def test_mjcf_free_joint_is_the_floating_base(tmp_path):
    """An MJCF whose top body has a <freejoint>: loaded as a floating base, its mass matrix as MuJoCo's."""
    import mujoco

    tree, text = mjcf_models.weld_leg()
    text = text.replace('<body name="thigh" pos="0.0 0.0 0.0">', '<body name="pelvis" pos="0 0 1"><freejoint name="pelvis_free"/>'
                        '<inertial pos="0 0 0.1" mass="5" diaginertia="0.05 0.04 0.03"/><body name="thigh" pos="0.0 0.0 0.0">')
    text = text.replace("  </worldbody>", "  </body>\n  </worldbody>")
    path = tmp_path / "floating_leg.xml"
    path.write_text(text)
    mech = closedloop.load_mechanism(path)
    assert mech.base_joint == "pelvis_free"
    coords = mech.mujoco_coordinates
    m, d = coords.model, mujoco.MjData(coords.model)
    rng = np.random.default_rng(11)
    q = pin.integrate(mech.model, coords.q(m.qpos0), rng.normal(scale=0.3, size=mech.model.nv))
    v = rng.normal(size=mech.model.nv)
    d.qpos[:], d.qvel[:] = coords.qpos(q), coords.velocity_map(q) @ v
    mujoco.mj_forward(m, d)
    M_mj = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M_mj)
    T = coords.velocity_map(q)
    M = pin.crba(mech.model, mech.create_data(), q)
    M = np.triu(M) + np.triu(M, 1).T
    assert np.abs(M - T.T @ M_mj @ T).max() < 1e-10
    # MuJoCo's free joint takes world-axes linear velocity; the kinetic energies agree through T.
    assert abs(v @ M @ v - d.qvel @ M_mj @ d.qvel) < 1e-10


def test_free_joint_on_a_fixed_base_route_is_one_line(tmp_path):
    """root='free_flyer' is for a URDF; an MJCF's base is its own <freejoint>: one line."""
    path = mjcf_models.write("four_bar", tmp_path)
    with pytest.raises(ParameterError, match="root='free_flyer' is for a URDF"):
        closedloop.load_mechanism(path, root="free_flyer")
