"""Ball joints written as three revolutes: merged into spherical joints on request, simulated either way.

Two routes to the same mechanism: the test mechanisms' ball joints as
Pinocchio spherical joints (the closures file rewrites them), and as three
revolutes through massless links (tests/models/revolute_balls.py). Merging
(``merge_ball_joints=True``) must give back the first route's model; left
as revolutes, the simulator must follow the same motion, and say so when
a ball nears gimbal lock.
"""

import numpy as np
import pinocchio as pin
import pytest

from rrc_rrs_pin import closedloop
from rrc_rrs_pin.closedloop import SimulationError

from .models import mechanisms
from .models.revolute_balls import expand_balls, near_lock
from .test_closedloop_mechanisms import CASES

AGREEMENT = 1e-10  # relative: two exact routes to the same dynamics, rounding apart
PATH_TOLERANCE = 1e-6  # [rad]: the acceptance bound on the shared joints


def _load(spec, folder, theta, **options):
    urdf, closures = spec.write(folder)
    mech = closedloop.load_mechanism(urdf, closures, visuals=False, **options)
    return mech, closedloop.assemble(mech, theta, pin.neutral(mech.model)).q


@pytest.mark.parametrize("name", ["rssr_yaml", "delta"])
def test_merging_three_revolutes_gives_the_spherical_model(name, tmp_path, rng):
    """merge_ball_joints=True: the same joints (names, kinds, sizes), inertias, closures and forward dynamics as spherical joints."""
    builder, _, theta, _ = CASES[name]
    spherical, q = _load(builder(), tmp_path / "spherical", theta)
    merged, _ = _load(expand_balls(builder()), tmp_path / "merged", theta, merge_ball_joints=True)
    assert list(merged.model.names) == list(spherical.model.names)
    assert [j.shortname() for j in merged.model.joints] == [j.shortname() for j in spherical.model.joints]
    for a, b in zip(merged.model.inertias, spherical.model.inertias):
        assert np.allclose(a.toDynamicParameters(), b.toDynamicParameters(), atol=1e-14)
    data = spherical.create_data()
    assert np.abs(closedloop.closure_residual(merged, merged.create_data(), q)).max() < 1e-12
    v = closedloop.consistent_velocity(spherical, data, q, rng.normal(size=len(spherical.actuated)))
    tau = rng.normal(size=len(spherical.actuated))
    a_merged = closedloop.forward_dynamics(merged, q, v, tau).a
    a_spherical = closedloop.forward_dynamics(spherical, q, v, tau).a
    assert np.abs(a_merged - a_spherical).max() <= AGREEMENT * np.abs(a_spherical).max()


def test_three_revolutes_are_simulated_along_the_spherical_motion(tmp_path):
    """Unmerged revolute balls (orthogonal axes): the RSSR's 1 s swing keeps crank and rocker within 1e-6 rad of the spherical one's."""
    spherical, q_s = _load(mechanisms.rssr(), tmp_path / "spherical", [0.4])
    revolutes, q_r = _load(expand_balls(mechanisms.rssr()), tmp_path / "revolutes", [0.4])
    assert revolutes.model.nq == spherical.model.nq - 2 and revolutes.model.nv == spherical.model.nv  # angles, not quaternions

    def swing(mech, q0):
        return closedloop.simulate(mech, q0, np.zeros(mech.model.nv), lambda t, q, v: np.zeros(1), dt=1e-3, duration=1.0)

    sim_s, sim_r = swing(spherical, q_s), swing(revolutes, q_r)
    print(f"revolute balls: {sim_r.steps} steps, closest gimbal {min(v for k, (v, _) in sim_r.closest_singularity.items() if 'gimbal' in k):.2g}")
    for joint in ("crank", "rocker"):
        i_s, i_r = spherical.joint_index_q(joint), revolutes.joint_index_q(joint)
        assert np.abs(sim_s.q[:, i_s] - sim_r.q[:, i_r]).max() < PATH_TOLERANCE, joint
    assert sim_r.closure_drift <= 1e-8


def test_nearing_gimbal_lock_says_so_and_names_the_option(tmp_path):
    """A ball 3 degrees from gimbal lock: a "gimbal" event whose message recommends merge_ball_joints=True; merged, none."""
    spec = expand_balls(mechanisms.rssr(), axes=near_lock(0.05))
    mech, q0 = _load(spec, tmp_path / "near", [0.4])
    with pytest.raises(SimulationError, match=r"gimbal singularity at t = .*rod_(a|b)_ball, rod_\1_ball_2, rod_\1_ball_3.*merge_ball_joints=True"):
        closedloop.simulate(mech, q0, np.zeros(mech.model.nv), lambda t, q, v: np.zeros(1), dt=1e-3, duration=0.01, on_singularity="stop")
    merged, q_m = _load(spec, tmp_path / "merged", [0.4], merge_ball_joints=True)
    sim = closedloop.simulate(merged, q_m, np.zeros(merged.model.nv), lambda t, q, v: np.zeros(1), dt=1e-3, duration=0.01, on_singularity="stop")
    assert not any(e.kind == "gimbal" for e in sim.events)
