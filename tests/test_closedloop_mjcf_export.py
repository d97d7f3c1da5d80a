"""The generic MJCF export (closedloop.mjcf_twin): MuJoCo's own M, bias and equality residuals against Pinocchio."""

import subprocess
import sys

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from rrc_rrs_pin import closedloop
from rrc_rrs_pin.errors import ParameterError
from rrc_rrs_pin.rrc_rrs import kinematics
from tests.oracles import mjcf

from .conftest import random_poses
from .test_closedloop_mechanisms import case  # noqa: F401 -- the five generated mechanisms, assembled (a fixture)

MASS_TOLERANCE = 1e-12
"""mj_fullM against crba, relative to the largest entry: the same bodies and joints, summed in another order."""

BIAS_TOLERANCE = 1e-12
"""qfrc_bias against rnea(q, v, 0), relative to the largest entry: as the mass matrix."""

EQUALITY_TOLERANCE = 1e-10
"""MuJoCo's equality residuals (efc_pos) at an assembled q [m, rad]: the assembly's acceptance bound."""


def _mujoco(twin):
    model = mujoco.MjModel.from_xml_string(twin.xml)
    return model, mujoco.MjData(model)


def _load(twin, model, data, q, v):
    data.qpos[:] = twin.qpos(q)
    data.qvel[:] = twin.qvel(v)
    mujoco.mj_forward(model, data)


def _mass_and_bias_errors(mech, twin, rng, count=6):
    """Worst relative |mj_fullM - crba| and |qfrc_bias - rnea(q, v, 0)| at random tree states (off the closures too)."""
    model, data = _mujoco(twin)
    pdata = mech.create_data()
    worst_mass = worst_bias = 0.0
    for _ in range(count):
        q = pin.normalize(mech.model, rng.uniform(-np.pi, np.pi, mech.model.nq))
        v = rng.normal(size=mech.model.nv)
        _load(twin, model, data, q, v)
        M = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, M)
        upper = pin.crba(mech.model, pdata, q)
        crba = np.triu(upper) + np.triu(upper, 1).T
        worst_mass = max(worst_mass, np.abs(twin.to_pinocchio_matrix(M) - crba).max() / np.abs(crba).max())
        rnea = pin.rnea(mech.model, pdata, q, v, np.zeros(mech.model.nv))
        worst_bias = max(worst_bias, np.abs(twin.to_pinocchio_v(data.qfrc_bias) - rnea).max() / np.abs(rnea).max())
    return worst_mass, worst_bias


def _equality_residual(twin, q):
    model, data = _mujoco(twin)
    _load(twin, model, data, q, np.zeros(model.nv))
    rows = data.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY
    return rows.sum(), np.abs(data.efc_pos[rows]).max(initial=0.0)


def test_twin_mass_matrix_and_bias_equal_crba_and_rnea(case, rng):  # noqa: F811
    """On every test mechanism, the twin's mj_fullM is crba and its qfrc_bias is rnea(q, v, 0), at random tree states."""
    name, _, mech, _ = case
    mass, bias = _mass_and_bias_errors(mech, closedloop.mjcf_twin(mech), rng)
    print(f"{name}: mj_fullM vs crba {mass:.1e}, qfrc_bias vs rnea {bias:.1e} (relative)")
    assert mass <= MASS_TOLERANCE and bias <= BIAS_TOLERANCE


def test_twin_closures_hold_at_the_assembly(case):  # noqa: F811
    """Each closure is one MuJoCo equality (3 rows connect, 6 rows weld), and all of them hold at the assembled q."""
    name, _, mech, assembly = case
    twin = closedloop.mjcf_twin(mech)
    rows, residual = _equality_residual(twin, assembly.q)
    print(f"{name}: {rows} equality rows, residual {residual:.1e}")
    assert rows == mech.constraint_rows
    assert residual <= EQUALITY_TOLERANCE
    # and they do not hold away from it: the check can fail
    assert _equality_residual(twin, pin.integrate(mech.model, assembly.q, np.full(mech.model.nv, 0.05)))[1] > 1e-3


def test_twin_state_maps_are_mujocos_own_addresses(case):  # noqa: F811
    """The twin's qpos and dof addresses per joint are MuJoCo's jnt_qposadr and jnt_dofadr, by joint name."""
    _, _, mech, _ = case
    twin = closedloop.mjcf_twin(mech)
    model, _ = _mujoco(twin)
    for joint, qadr, vadr in zip(twin.joints, twin.qpos_index, twin.dof_index):
        assert (model.joint(joint).qposadr[0], model.joint(joint).dofadr[0]) == (qadr, vadr)
    assert sorted(twin.joints) == sorted(mech.model.names[1:])


def test_twin_mass_matrix_equals_the_hand_written_mjcf(case, rng):  # noqa: F811
    """The export's mj_fullM equals that of the test model's own hand-written MJCF (tests/models/tree.py), in MuJoCo alone."""
    name, spec, mech, _ = case
    twin = closedloop.mjcf_twin(mech)
    exported, exported_data = _mujoco(twin)
    written = mujoco.MjModel.from_xml_string(spec.mjcf())
    written_data = mujoco.MjData(written)
    for _ in range(3):
        q = pin.normalize(mech.model, rng.uniform(-np.pi, np.pi, mech.model.nq))
        _load(twin, exported, exported_data, q, np.zeros(mech.model.nv))
        for joint in twin.joints:  # the hand-written model, filled joint by joint by name from the twin's qpos
            src, dst = exported.joint(joint), written.joint(joint)
            size = 4 if src.type[0] == mujoco.mjtJoint.mjJNT_BALL else 1
            written_data.qpos[dst.qposadr[0] : dst.qposadr[0] + size] = exported_data.qpos[src.qposadr[0] : src.qposadr[0] + size]
        mujoco.mj_forward(written, written_data)
        M_exported, M_written = np.zeros((exported.nv,) * 2), np.zeros((written.nv,) * 2)
        mujoco.mj_fullM(exported, exported_data, M_exported)
        mujoco.mj_fullM(written, written_data, M_written)
        order_e = [exported.joint(j).dofadr[0] for j in twin.joints]
        order_w = [written.joint(j).dofadr[0] for j in twin.joints]
        dofs_e = np.concatenate([np.arange(a, a + (3 if exported.joint(j).type[0] == mujoco.mjtJoint.mjJNT_BALL else 1)) for a, j in zip(order_e, twin.joints)])
        dofs_w = np.concatenate([np.arange(a, a + (3 if written.joint(j).type[0] == mujoco.mjtJoint.mjJNT_BALL else 1)) for a, j in zip(order_w, twin.joints)])
        difference = M_exported[np.ix_(dofs_e, dofs_e)] - M_written[np.ix_(dofs_w, dofs_w)]
        assert np.abs(difference).max() <= MASS_TOLERANCE * np.abs(M_written).max(), name


@pytest.fixture(scope="module")
def paper_twin(mech):
    return mjcf.twin(mech)


def test_paper_twin_merges_the_massless_sliders_and_matches_pinocchio(mech, paper_twin, rng):
    """The 2-RRC/1-RRS's twin carries slider and roll on one body, and its M and bias are crba and rnea."""
    model, _ = _mujoco(paper_twin)
    assert model.nbody == (mech.model.njoints - 1) - 2 + 1  # one body per joint, less the two massless sliders, plus the world
    assert model.joint("leg2_slide").bodyid[0] == model.joint("leg2_roll").bodyid[0]
    mass, bias = _mass_and_bias_errors(mech, paper_twin, rng)
    assert mass <= MASS_TOLERANCE and bias <= BIAS_TOLERANCE


def test_paper_twin_closures_hold_on_the_workspace(mech, paper_twin, rng):
    """The connect at P1 and the weld at P3 hold at the closed-form inverse kinematics of random poses."""
    for pose in random_poses(rng, 4):
        rows, residual = _equality_residual(paper_twin, kinematics.inverse_kinematics(mech, pose).q)
        assert rows == 9 and residual <= EQUALITY_TOLERANCE


def test_paper_twin_mass_matrix_equals_the_hand_written_mjcf(mech, paper_twin, rng):
    """The generic export and tests/oracles/mjcf.py's hand-written MJCF give MuJoCo the same mass matrix."""
    exported, exported_data = _mujoco(paper_twin)
    written = mjcf.load_model(mech.params)
    written_data = mujoco.MjData(written)
    names = list(paper_twin.joints)
    for _ in range(3):
        q = rng.uniform(-np.pi, np.pi, mech.model.nq)
        for model, data in ((exported, exported_data), (written, written_data)):
            for joint in names:
                data.qpos[model.joint(joint).qposadr[0]] = q[mech.joint_index_q(joint)]
            mujoco.mj_forward(model, data)
        matrices = []
        for model, data in ((exported, exported_data), (written, written_data)):
            M = np.zeros((model.nv, model.nv))
            mujoco.mj_fullM(model, data, M)
            dofs = [model.joint(j).dofadr[0] for j in names]
            matrices.append(M[np.ix_(dofs, dofs)])
        assert np.abs(matrices[0] - matrices[1]).max() <= MASS_TOLERANCE * np.abs(matrices[1]).max()


def test_the_paper_platform_inertia_is_refused_without_an_override(mech):
    """The paper's platform inertia breaks MuJoCo's triangle inequality: one line naming the joint, the moments and the fix."""
    with pytest.raises(ParameterError, match=r"joint 'leg2_roll' has principal moments .* triangle inequality .* inertias="):
        closedloop.mjcf_twin(mech)


def test_pd_actuators_apply_feed_forward_plus_pd(case, rng):  # noqa: F811
    """With kp, kd, MuJoCo's actuator force is ctrl - kp q - kd q_dot on each actuated joint."""
    _, _, mech, assembly = case
    kp, kd = 30.0, 2.0
    twin = closedloop.mjcf_twin(mech, kp=kp, kd=kd)
    model, data = _mujoco(twin)
    v = rng.normal(size=mech.model.nv)
    _load(twin, model, data, assembly.q, v)
    data.ctrl[:] = rng.normal(size=len(mech.actuated))
    mujoco.mj_forward(model, data)
    expected = data.ctrl - kp * mech.actuator_angles(assembly.q) - kd * v[mech.actuated_v]
    np.testing.assert_allclose(data.actuator_force, expected, rtol=0, atol=1e-12)


def test_armature_is_carried_over(case, rng):  # noqa: F811
    """Joint armature enters crba; the twin writes it, so mj_fullM still equals crba."""
    _, _, mech, _ = case
    model = pin.Model(mech.model)
    model.armature[:] = 0.0
    for joint in model.joints[1:]:
        model.armature[joint.idx_v : joint.idx_v + joint.nv] = rng.uniform(0.01, 0.1)
    armed = type(mech)(**{**{f: getattr(mech, f) for f in mech.__dataclass_fields__}, "model": model})
    mass, _ = _mass_and_bias_errors(armed, closedloop.mjcf_twin(armed), rng, count=2)
    assert mass <= MASS_TOLERANCE


def test_bad_export_options_are_rejected(case):  # noqa: F811
    """A non-positive step, negative gains or an unknown joint in inertias are one-line ParameterErrors."""
    _, _, mech, _ = case
    with pytest.raises(ParameterError, match="timestep must be > 0 s, got 0.0"):
        closedloop.mjcf_twin(mech, timestep=0.0)
    with pytest.raises(ParameterError, match="kp=-1"):
        closedloop.mjcf_twin(mech, kp=-1.0)
    joint = mech.actuated[0]
    with pytest.raises(ParameterError, match=f"unknown joint in inertias '{joint}x'; did you mean '{joint}'"):
        closedloop.mjcf_twin(mech, inertias={joint + "x": pin.Inertia.Random()})


def _tree_mechanism(model: pin.Model) -> closedloop.Mechanism:
    """A Mechanism of a bare tree: no closures, no actuators (the export needs neither)."""
    none = np.zeros(0, int)
    return closedloop.Mechanism(model, None, (), (), pin.StdVec_RigidConstraintModel(), (), none, none, np.arange(model.nv), "")


def test_every_joint_kind_is_written_as_its_counterpart(rng):
    """Fixed-axis, unaligned and unbounded revolutes, prismatic, ball and universal joints, rotated placements, and a
    massless body merged into its child across a rotated placement: mj_fullM is crba and qfrc_bias is rnea(q, v, 0)."""
    model = pin.Model()
    kinds = [
        ("hinge_x", pin.JointModelRX()),
        ("universal", pin.JointModelUniversal(np.array([0.0, 0.0, 1.0]), np.array([0.6, 0.8, 0.0]))),
        ("unaligned", pin.JointModelRevoluteUnaligned(0.0, 0.6, 0.8)),
        ("unbounded", pin.JointModelRUBZ()),
        ("slider", pin.JointModelPrismaticUnaligned(0.0, 0.8, 0.6)),
        ("ball", pin.JointModelSpherical()),
        ("slider_y", pin.JointModelPY()),
    ]
    parent = 0
    for k, (name, joint) in enumerate(kinds):
        placement = pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(size=3) * 0.2)
        parent = model.addJoint(parent if k != 4 else 1, joint, placement, name)  # the slider branches off the first body
        if name == "unaligned":
            continue  # massless: its body is merged into the unbounded joint's
        body = pin.Inertia.FromBox(rng.uniform(0.5, 2.0), *rng.uniform(0.05, 0.3, 3))
        model.appendBodyToJoint(parent, body.se3Action(pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(size=3) * 0.1)), pin.SE3.Identity())
    mech = _tree_mechanism(model)
    twin = closedloop.mjcf_twin(mech)
    mj_model, _ = _mujoco(twin)
    assert mj_model.joint("universal_2").bodyid[0] == mj_model.joint("universal").bodyid[0]
    assert mj_model.joint("unbounded").bodyid[0] == mj_model.joint("unaligned").bodyid[0]
    mass, bias = _mass_and_bias_errors(mech, twin, rng)
    assert mass <= MASS_TOLERANCE and bias <= BIAS_TOLERANCE


def test_a_free_flyer_is_refused():
    """A joint type with no counterpart (a free flyer: only fixed bases are supported) is refused, naming the joint."""
    model = pin.Model()
    jid = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "float")
    model.appendBodyToJoint(jid, pin.Inertia.FromBox(1.0, 0.1, 0.2, 0.3), pin.SE3.Identity())
    mech = _tree_mechanism(model)
    with pytest.raises(ParameterError, match="joint 'float' is a JointModelFreeFlyer, which the MJCF export does not write"):
        closedloop.mjcf_twin(mech)


def test_a_massless_leaf_is_refused():
    """A massless body with no child joint cannot be merged: the error names its joint and the fix."""
    model = pin.Model()
    heavy = model.addJoint(0, pin.JointModelRX(), pin.SE3.Identity(), "heavy")
    model.appendBodyToJoint(heavy, pin.Inertia.FromBox(1.0, 0.1, 0.2, 0.3), pin.SE3.Identity())
    model.addJoint(heavy, pin.JointModelRY(), pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.2])), "empty")
    mech = _tree_mechanism(model)
    with pytest.raises(ParameterError, match="joint 'empty' has no mass and 0 child joints.*give it a mass"):
        closedloop.mjcf_twin(mech)


def test_export_module_does_not_import_mujoco():
    """Writing a twin needs no MuJoCo: it is a test and benchmark dependency only."""
    code = "import sys; from rrc_rrs_pin.closedloop import _mjcf_export; print('mujoco' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
