"""Loading a mechanism from files: the closures TOML, Gepetto's robot.yaml, joint rewrites and clear errors."""

import numpy as np
import pinocchio as pin
import pytest
from pathlib import Path

import rrc_rrs_pin
from rrc_rrs_pin import closedloop
from rrc_rrs_pin.closedloop import ClosureSpec, ParameterError

from .models import mechanisms


@pytest.fixture
def rssr_files(tmp_path):
    """The RSSR's URDF with both closures files beside it."""
    spec = mechanisms.rssr()
    urdf, toml = spec.write(tmp_path)
    _, yaml = spec.write(tmp_path, yaml=True)
    return spec, urdf, toml, yaml


def test_toml_and_robot_yaml_describe_the_same_mechanism(rssr_files):
    """Both closures formats give the same tree, closures, actuation and constraint placements."""
    _, urdf, toml, yaml = rssr_files
    a = closedloop.load_mechanism(urdf, toml, visuals=False)
    b = closedloop.load_mechanism(urdf, yaml, visuals=False)
    assert (a.model.nq, a.model.nv) == (b.model.nq, b.model.nv) == (10, 8)
    assert a.actuated == b.actuated == ("crank",)
    assert [(c.kind, c.frame1, c.frame2) for c in a.closures] == [(c.kind, c.frame1, c.frame2) for c in b.closures]
    for ca, cb in zip(a.constraint_models, b.constraint_models):
        assert (ca.joint1_id, ca.joint2_id) == (cb.joint1_id, cb.joint2_id)
        assert ca.joint1_placement.isApprox(cb.joint1_placement) and ca.joint2_placement.isApprox(cb.joint2_placement)


def test_spherical_rewrite_makes_true_ball_joints(rssr_files):
    """SPHERICAL in robot.yaml turns the URDF placeholders into pin.JointModelSpherical (nq 4, nv 3)."""
    _, urdf, _, yaml = rssr_files
    mech = closedloop.load_mechanism(urdf, yaml, visuals=False)
    for name in ("rod_a_ball", "rod_b_ball"):
        joint = mech.model.joints[mech.model.getJointId(name)]
        assert joint.shortname() == "JointModelSpherical" and (joint.nq, joint.nv) == (4, 3)
    # The rewrite keeps every body: the tree's total mass is the URDF's.
    assert sum(i.mass for i in mech.model.inertias) == pytest.approx(sum(b.mass for b in mechanisms.rssr().bodies), rel=1e-14)
    # ... and every frame where it was: in the neutral configuration the weld is closed.
    assert np.abs(closedloop.closure_residual(mech, mech.create_data(), pin.neutral(mech.model))).max() < 1e-15


@pytest.mark.parametrize("kind", ["3d", "3D", "6d", "6D"])
def test_robot_yaml_kinds_in_any_case(tmp_path, kind):
    """type: 3D, 3d, 6D and 6d are all understood."""
    path = tmp_path / "robot.yaml"
    path.write_text(f"closed_loop: [[a, b]]\ntype: [{kind}]\nname_mot: [m]\n")
    assert ClosureSpec.from_file(path).closures[0].kind == kind.lower()


def test_fixed_rewrite_locks_a_joint(tmp_path):
    """FIXED locks a joint at its neutral value: one joint fewer in the tree."""
    spec = mechanisms.four_bar()
    urdf, _ = spec.write(tmp_path)
    closures = tmp_path / "robot.yaml"
    closures.write_text(
        "closed_loop: [[coupler_tip, rocker_tip]]\ntype: [3D]\nname_mot: [crank_joint]\njoint_name: [rocker_joint]\njoint_type: [FIXED]\n"
    )
    mech = closedloop.load_mechanism(urdf, closures, visuals=False)
    assert mech.model.nv == 2 and not mech.model.existJointName("rocker_joint")


def test_missing_mesh_is_one_clear_error_and_visuals_false_needs_none(tmp_path):
    """A URDF whose mesh is missing loads with visuals=False; with visuals it names the fix."""
    spec = mechanisms.four_bar()
    urdf, closures = spec.write(tmp_path)
    text = urdf.read_text().replace(
        '<link name="crank">', '<link name="crank"><visual><geometry><mesh filename="package://nowhere/built.stl"/></geometry></visual>'
    )
    urdf.write_text(text)
    assert closedloop.load_mechanism(urdf, closures, visuals=False).visual_model is None
    with pytest.raises(ParameterError, match="visuals=False"):
        closedloop.load_mechanism(urdf, closures)


def test_top_level_load_mechanism_dispatches():
    """rrc_rrs_pin.load_mechanism() is the paper's mechanism; with files, any mechanism; a URDF alone is refused."""
    paper = rrc_rrs_pin.load_mechanism()
    assert paper.actuated == ("leg1_hip", "leg2_hip", "leg3_hip") and paper.params is not None
    urdf = Path(__file__).resolve().parent.parent / "examples" / "five_bar" / "five_bar.urdf"
    with pytest.raises(ParameterError, match="is a URDF: it needs a closures file"):
        rrc_rrs_pin.load_mechanism(urdf)
    with pytest.raises(ParameterError, match="the paper's mechanism takes visuals= only"):
        rrc_rrs_pin.load_mechanism(root="free_flyer")


def test_files_through_the_top_level_loader(rssr_files):
    """rrc_rrs_pin.load_mechanism(urdf, closures) gives the generic mechanism."""
    _, urdf, _, yaml = rssr_files
    mech = rrc_rrs_pin.load_mechanism(urdf, yaml, visuals=False)
    assert isinstance(mech, closedloop.Mechanism) and mech.actuated == ("crank",)


def test_unknown_frame_names_the_closest(tmp_path):
    """A closure naming a missing frame raises ParameterError suggesting the closest frame."""
    spec = mechanisms.four_bar()
    urdf, closures = spec.write(tmp_path)
    closures.write_text(closures.read_text().replace('"rocker_tip"', '"rocker_tipp"'))
    with pytest.raises(ParameterError, match="unknown frame 'rocker_tipp'; did you mean 'rocker_tip'"):
        closedloop.load_mechanism(urdf, closures, visuals=False)


@pytest.mark.parametrize(
    "text, message",
    [
        ("closed_loop: [[a, b]]\ntype: [4D]\nname_mot: [m]\n", "kind '4D'"),
        ("closed_loop: [[a, b]]\ntype: [3D, 6D]\nname_mot: [m]\n", "same length"),
        ("closed_loop: [[a, b]]\ntype: [3D]\n", "name_mot"),
        ("closed_loop: [[a]]\ntype: [3D]\nname_mot: [m]\n", "must be a pair"),
        ("closed_loop: [[a, b]]\ntype: [3D]\nname_mot: [m]\njoint_name: [j]\njoint_type: [CARDAN]\n", "SPHERICAL, FIXED"),
        ("closed_loop: [[a, b]\n", "not valid YAML"),
    ],
)
def test_malformed_robot_yaml_is_one_clear_error(tmp_path, text, message):
    """Each malformed robot.yaml raises ParameterError naming what is wrong."""
    path = tmp_path / "robot.yaml"
    path.write_text(text)
    with pytest.raises(ParameterError, match=message):
        ClosureSpec.from_file(path)


@pytest.mark.parametrize(
    "mapping, message",
    [
        ({"actuated": ["a"], "closure": [{"name": "c", "kind": "4d", "frame1": "a", "frame2": "b"}]}, "kind '4d'"),
        ({"actuated": ["a"], "closure": [{"name": "c", "kind": "3d", "frame1": "a"}]}, "lacks frame2"),
        ({"closure": []}, "actuated"),
        ({"actuated": ["a"], "joint_types": {"j": "cardan"}}, "SPHERICAL, FIXED"),
        ({"actuated": ["a"], "closures": []}, "unknown key"),
    ],
)
def test_malformed_closures_toml_is_one_clear_error(mapping, message):
    """Each malformed closures mapping raises ParameterError naming the entry."""
    with pytest.raises(ParameterError, match=message):
        ClosureSpec.from_mapping(mapping)


def test_missing_files_are_one_line(tmp_path):
    """A missing URDF or closures file raises ParameterError naming the path."""
    with pytest.raises(ParameterError, match="cannot read URDF"):
        closedloop.load_mechanism(tmp_path / "none.urdf", tmp_path / "none.toml")
    urdf, _ = mechanisms.four_bar().write(tmp_path)
    with pytest.raises(ParameterError, match="cannot read closures file"):
        closedloop.load_mechanism(urdf, tmp_path / "none.toml")


def test_actuating_a_ball_joint_is_refused(tmp_path):
    """Only 1-DOF joints can be actuated; a ball joint is named in the error."""
    spec = mechanisms.rssr()
    spec.actuated = ["rod_a_ball"]
    urdf, closures = spec.write(tmp_path)
    with pytest.raises(ParameterError, match="actuated joint 'rod_a_ball' has 3 velocities"):
        closedloop.load_mechanism(urdf, closures, visuals=False)


def test_rewrite_keeps_the_other_joints_data(rssr_files):
    """A URDF damping and limits on a kept joint survive the spherical rewrite of its neighbours."""
    _, urdf, _, yaml = rssr_files
    text = urdf.read_text().replace(
        '<joint name="rocker" type="revolute">', '<joint name="rocker" type="revolute"><dynamics damping="0.25" friction="0.5"/>'
    )
    urdf.write_text(text)
    plain = pin.buildModelFromUrdf(str(urdf))
    mech = closedloop.load_mechanism(urdf, yaml, visuals=False)
    i_old, i_new = plain.joints[plain.getJointId("rocker")].idx_v, mech.joint_index_v("rocker")
    assert plain.damping[i_old] == 0.25
    assert (mech.model.damping[i_new], mech.model.friction[i_new]) == (0.25, 0.5)
    assert mech.model.upperPositionLimit[mech.joint_index_q("rocker")] == plain.upperPositionLimit[plain.joints[plain.getJointId("rocker")].idx_q]


def test_robot_yaml_with_fixed_and_spherical_rewrites_loads(tmp_path):
    """FIXED and SPHERICAL together (pin 4.1's reduction refused the copied limits before) keep every kept joint's limits."""
    spec = mechanisms.leg()
    urdf, yaml = spec.write(tmp_path, yaml=True)
    yaml.write_text(spec.robot_yaml().replace("joint_name: [", "joint_name: [ankle_roll, ").replace("joint_type: [", "joint_type: [FIXED, "))
    mech = closedloop.load_mechanism(urdf, yaml, visuals=False)
    plain = pin.buildModelFromUrdf(str(urdf))
    assert not mech.model.existJointName("ankle_roll") and mech.model.nv == plain.nv - 1 + 2 * 2  # two balls of 3 for 1 each
    for name in ("hip_pitch", "knee", "left_motor", "ankle_pitch"):
        old, new = plain.joints[plain.getJointId(name)].idx_v, mech.joint_index_v(name)
        for limit in ("lowerVelocityLimit", "upperVelocityLimit", "lowerEffortLimit", "upperEffortLimit"):
            assert getattr(mech.model, limit)[new] == getattr(plain, limit)[old] != 0.0, (name, limit)
    assert mech.model.joints[mech.model.getJointId("left_rod_top")].shortname() == "JointModelSpherical"


def test_ujoint_rewrite_is_a_two_axis_joint(tmp_path):
    """UJOINT_XY makes a pin.JointModelUniversal: x, then the turned y, as Gepetto's RX + RY pair; the rods lose their spin."""
    spec = mechanisms.leg()
    urdf, yaml = spec.write(tmp_path, yaml=True)
    yaml.write_text(spec.robot_yaml().replace("SPHERICAL", "UJOINT_XY"))
    mech = closedloop.load_mechanism(urdf, yaml, visuals=False)
    joint = mech.model.joints[mech.model.getJointId("left_rod_top")]
    assert (joint.shortname(), joint.nq, joint.nv) == ("JointModelUniversal", 2, 2)
    # Gepetto's loader: an RX joint at the URDF joint's placement, then an RY at the identity.
    plain = pin.buildModelFromUrdf(str(urdf))
    pair = pin.Model()
    jid = plain.getJointId("left_rod_top")
    chain = []
    j = jid
    while j:
        chain.insert(0, j)
        j = plain.parents[j]
    parent = 0
    for k in chain[:-1]:
        parent = pair.addJoint(parent, plain.joints[k], plain.jointPlacements[k], plain.names[k])
    parent = pair.addJoint(parent, pin.JointModelRX(), plain.jointPlacements[jid], "x")
    parent = pair.addJoint(parent, pin.JointModelRY(), pin.SE3.Identity(), "y")
    rng = np.random.default_rng(7)
    data, pair_data = mech.create_data(), pair.createData()
    for _ in range(5):
        angles = rng.uniform(-1.0, 1.0, size=len(chain) + 1)
        q = pin.neutral(mech.model)
        for k, value in zip(chain[:-1], angles):
            q[mech.joint_index_q(plain.names[k])] = value
        q[joint.idx_q : joint.idx_q + 2] = angles[-2:]
        pin.forwardKinematics(mech.model, data, q)
        pin.forwardKinematics(pair, pair_data, angles)
        assert data.oMi[joint.id].isApprox(pair_data.oMi[pair.njoints - 1], 1e-14)
    theta, guess = np.array([0.1, 0.2, 0.0, 0.0]), pin.neutral(mech.model)
    report = closedloop.mobility_report(mech, closedloop.assemble(mech, theta, guess).q)
    assert (report.mobility, report.internal) == (4, ())  # with ball tops: 4 + 2 spin modes


def test_ujoint_rewrite_names_its_axes():
    """A UJOINT needs two different axes: UJOINT or UJOINT_XX is one line listing the valid forms."""
    for kind in ("UJOINT", "UJOINT_XX", "UJOINT_XW"):
        with pytest.raises(ParameterError, match=r"valid: SPHERICAL, FIXED, UJOINT_<a><b>"):
            ClosureSpec.from_mapping({"actuated": ["a"], "joint_types": {"j": kind}})
