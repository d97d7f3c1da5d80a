"""The MJCF of the mechanism, checked against Pinocchio through MuJoCo's own dynamics quantities."""

import subprocess
import sys

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from rrc_rrs_pin.rrc_rrs import _reduced_terms as terms
from rrc_rrs_pin.rrc_rrs import kinematics
from tests.oracles import mjcf
from rrc_rrs_pin.errors import ParameterError
from rrc_rrs_pin.rrc_rrs.grid_law import GridTorqueLaw
from rrc_rrs_pin.rrc_rrs.parameters import Parameters
from rrc_rrs_pin.rrc_rrs.trajectory import PeriodicScreening

from .conftest import random_poses

MASS_TOLERANCE = 1e-12
"""MuJoCo's mass matrix against crba [kg m^2]: the same bodies and joints, summed in another order."""

KKT_TOLERANCE = 1e-9
"""Relative agreement of MuJoCo's exactly closed KKT accelerations with the reduced dynamics."""


@pytest.fixture(scope="module")
def mj():
    """MuJoCo model and data of the paper's mechanism, with plain torque motors."""
    model = mjcf.load_model(Parameters())
    return model, mujoco.MjData(model)


def _maps(mech, model):
    """Tree joint order -> MuJoCo's qpos and dof addresses, by joint name."""
    names = [mech.model.names[j] for j in range(1, mech.model.njoints)]
    qadr = np.array([model.joint(n).qposadr[0] for n in names])
    vadr = np.array([model.joint(n).dofadr[0] for n in names])
    qidx = np.array([mech.joint_index_q(n) for n in names])
    vidx = np.array([mech.joint_index_v(n) for n in names])
    return qadr, vadr, qidx, vidx


def _load(mech, model, data, q, v):
    qadr, vadr, qidx, vidx = _maps(mech, model)
    data.qpos[qadr] = q[qidx]
    data.qvel[vadr] = v[vidx]
    mujoco.mj_forward(model, data)


def _tree_matrix(mech, model, data):
    _, vadr, _, vidx = _maps(mech, model)
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full)
    M = np.zeros_like(full)
    M[np.ix_(vidx, vidx)] = full[np.ix_(vadr, vadr)]
    return M


def test_mujoco_mass_matrix_equals_crba(mech, mj, rng):
    """mj_fullM on the MJCF equals pin.crba on the URDF at random tree configurations (not only closed ones)."""
    model, data = mj
    pdata = mech.create_data()
    for _ in range(10):
        q, v = rng.uniform(-np.pi, np.pi, mech.model.nq), np.zeros(mech.model.nv)
        _load(mech, model, data, q, v)
        assert np.abs(_tree_matrix(mech, model, data) - pin.crba(mech.model, pdata, q)).max() <= MASS_TOLERANCE


def test_mujoco_bias_equals_rnea_at_zero_acceleration(mech, mj, rng):
    """MuJoCo's qfrc_bias (Coriolis and gravity) equals rnea(q, v, 0) of the URDF tree."""
    model, data = mj
    pdata = mech.create_data()
    _, vadr, _, vidx = _maps(mech, model)
    for _ in range(5):
        q, v = rng.uniform(-np.pi, np.pi, mech.model.nq), rng.normal(size=mech.model.nv)
        _load(mech, model, data, q, v)
        bias = np.zeros(mech.model.nv)
        bias[vidx] = data.qfrc_bias[vadr]
        expected = pin.rnea(mech.model, pdata, q, v, np.zeros(mech.model.nv))
        assert np.abs(bias - expected).max() <= 1e-12 * np.abs(expected).max()


def _site_jacobians(model, data, site):
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, data, jacp, jacr, model.site(site).id)
    dp, dr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    mujoco.mj_jacDot(model, data, dp, dr, data.site(site).xpos, model.site(site).bodyid[0])
    return jacp, jacr, dp, dr


def test_mujoco_kkt_accelerations_equal_the_reduced_dynamics(mech, mj, rng):
    """MuJoCo's M, bias, site Jacobians and mj_jacDot, closed by an exact KKT solve, give the reduced theta_ddot.

    Nothing from Pinocchio enters the MuJoCo side; MuJoCo's soft constraint
    solver is not used (it is not exact enough to check accelerations).
    """
    model, data = mj
    kc = terms.ReducedConstants.from_parameters(mech.params, kinematics.PAPER_MODE)
    for x in random_poses(rng, 4):
        xd, tau = rng.normal(size=3) * 0.3, rng.normal(size=3) * 20.0
        motion = kinematics.tree_motion(mech, x, xd, np.zeros(3))
        _load(mech, model, data, motion.q[0], motion.v[0])
        tip, p1, sleeve, p3 = (_site_jacobians(model, data, s) for s in ("leg1_tip", "platform_P1", "leg3_sleeve", "platform_P3"))
        J = np.vstack([tip[0] - p1[0], sleeve[0] - p3[0], sleeve[1] - p3[1]])
        Jdot = np.vstack([tip[2] - p1[2], sleeve[2] - p3[2], sleeve[3] - p3[3]])
        M = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, M)
        force = -data.qfrc_bias.copy()
        for k, name in enumerate(mech.actuated):
            force[model.joint(name).dofadr[0]] += tau[k]
        kkt = np.block([[M, J.T], [J, np.zeros((len(J), len(J)))]])
        rhs = np.concatenate([force, -Jdot @ data.qvel])
        a_mj = np.linalg.lstsq(kkt, rhs, rcond=None)[0][: model.nv]  # unique a; the redundant rows only split lam
        theta_ddot_mj = np.array([a_mj[model.joint(name).dofadr[0]] for name in mech.actuated])
        m, b, legs, _ = terms.evaluate(kc, tuple(x), tuple(xd), terms.SCALAR)
        rhs_x = [sum(legs[l][2][i] * tau[l] for l in range(3)) - b[i] for i in range(3)]
        xdd = np.array(terms.solve_symmetric(m, rhs_x))
        theta_ddot = np.array([np.dot(legs[l][2], xdd) + legs[l][6] for l in range(3)])
        assert np.abs(theta_ddot - theta_ddot_mj).max() <= KKT_TOLERANCE * np.abs(theta_ddot_mj).max()
        assert np.abs(J @ a_mj + Jdot @ data.qvel).max() < 1e-9  # the KKT solve closed the loops exactly


def test_pd_actuators_apply_the_grid_law(mech):
    """With kp, kd in the MJCF, ctrl = tau_ff + kp theta_d + kd theta_dot_d makes MuJoCo's actuator force GridTorqueLaw's tau."""
    kp, kd = 300.0, 15.0
    model = mjcf.load_model(mech.params, kp=kp, kd=kd)
    data = mujoco.MjData(model)
    trajectory = PeriodicScreening()
    law = GridTorqueLaw.computed_torque(mech, trajectory, 1e-3, kp=kp, kd=kd, duration=0.5)
    tau_ff, theta_d, theta_dot_d = law.tables
    k = 300  # grid time 0.15 s
    motion = kinematics.tree_motion(mech, kinematics.CENTRE_POSE, [0.05, -0.02, 0.3], np.zeros(3))
    _load(mech, model, data, motion.q[0], motion.v[0])
    data.ctrl[:] = tau_ff[k] + kp * theta_d[k] + kd * theta_dot_d[k]
    mujoco.mj_forward(model, data)
    expected = law(k * law.step, motion.q[0], motion.v[0])
    np.testing.assert_allclose(data.actuator_force, expected, rtol=0, atol=1e-12)


def test_platform_inertia_is_made_valid_keeping_jx(mech):
    """The paper's platform inertia breaks the triangle inequality; the MJCF keeps Jx and makes Jz = Jx + Jy."""
    p = Parameters()
    assert not p.platform_inertia_is_physical
    jx, jy, jz = mjcf.platform_inertia(p)
    assert (jx, jy) == (p.Jx, p.Jy) and jz == pytest.approx(p.Jx + p.Jy)
    assert mjcf.platform_inertia(p.replace(Jz=0.1)) == (p.Jx, p.Jy, 0.1)  # a valid body is left alone


def test_mjcf_module_does_not_import_mujoco():
    """Importing tests.oracles.mjcf leaves mujoco unloaded: it is a test and benchmark dependency only."""
    code = "import sys, tests.oracles.mjcf; print('mujoco' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_bad_mjcf_options_are_rejected():
    """A non-positive time step or negative gains are ParameterErrors naming the value."""
    with pytest.raises(ParameterError, match="timestep"):
        mjcf.generate_mjcf(Parameters(), timestep=0.0)
    with pytest.raises(ParameterError, match="kp=-1"):
        mjcf.generate_mjcf(Parameters(), kp=-1.0)
