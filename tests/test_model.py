"""Model: the URDF, the closures file and the builder."""

import numpy as np
import pinocchio as pin
import pytest
import yourdfpy

from rrc_rrs_pin import closedloop
from rrc_rrs_pin.errors import ParameterError
from rrc_rrs_pin.rrc_rrs.model import ClosureSpec, build_mechanism
from rrc_rrs_pin.rrc_rrs.parameters import Parameters
from rrc_rrs_pin.resources import CLOSURES_PATH, URDF_PATH
from rrc_rrs_pin.rrc_rrs.urdf import generate_urdf

FK_TOLERANCE = 1e-12  # [m]; two FK implementations in double precision


def test_committed_urdf_is_generated():
    """urdf/rrc_rrs.urdf is exactly what the generator writes for the paper's parameters."""
    assert URDF_PATH.read_text() == generate_urdf(Parameters())


def test_tree_shape_and_closures(mech):
    """nq = nv = 10, 9 closure rows, three actuated hips."""
    assert (mech.model.nq, mech.model.nv) == (10, 10)
    assert mech.constraint_rows == 9
    assert mech.actuated == ("leg1_hip", "leg2_hip", "leg3_hip")
    assert [c.kind for c in mech.closures] == ["3d", "6d"]


def test_inertials_come_from_parameters():
    """Masses in the tree sum to the paper's total, and gravity is the paper's 9.8."""
    from rrc_rrs_pin.rrc_rrs.model import rrc_rrs_mechanism

    p = Parameters(m0=7.0, m11=0.5, g=9.5)
    mech = rrc_rrs_mechanism(p)
    total = sum(inertia.mass for inertia in mech.model.inertias)
    assert total == pytest.approx(7.0 + 0.5 + 0.34 + 0.35 + 0.38 + 0.35 + 0.38, rel=1e-14)
    assert mech.model.gravity.linear == pytest.approx([0.0, 0.0, -9.5])


def test_pinocchio_and_yourdfpy_agree_on_forward_kinematics(mech, rng):
    """Every link's world placement agrees between Pinocchio and yourdfpy at seeded random q."""
    robot = yourdfpy.URDF.load(str(URDF_PATH), build_scene_graph=True, load_meshes=False)
    data = mech.create_data()
    links = [name for name in robot.link_map]
    for _ in range(20):
        q = rng.uniform(-1.5, 1.5, mech.model.nq)
        pin.framesForwardKinematics(mech.model, data, q)
        robot.update_cfg({name: q[mech.joint_index_q(name)] for name in robot.actuated_joint_names})
        for link in links:
            T = robot.get_transform(link, robot.base_link)
            oMf = data.oMf[mech.frame_id(link)]
            assert np.abs(T[:3, 3] - oMf.translation).max() < FK_TOLERANCE, link
            assert np.abs(T[:3, :3] - oMf.rotation).max() < FK_TOLERANCE, link


def test_missing_frame_names_the_closest_one():
    """A closures file naming a missing frame raises with a suggestion."""
    spec = ClosureSpec.from_mapping(
        {"actuated": ["leg1_hip"], "closure": [{"name": "c", "kind": "3d", "frame1": "leg1_tipp", "frame2": "platform_P1"}]}
    )
    with pytest.raises(ParameterError, match="unknown frame 'leg1_tipp'; did you mean 'leg1_tip'"):
        build_mechanism(URDF_PATH.read_text(), spec)


def test_bad_closure_kind_and_missing_keys():
    """Malformed closures entries raise ParameterError naming the entry."""
    with pytest.raises(ParameterError, match="kind '4d'"):
        ClosureSpec.from_mapping({"actuated": ["a"], "closure": [{"name": "c", "kind": "4d", "frame1": "a", "frame2": "b"}]})
    with pytest.raises(ParameterError, match="lacks frame2"):
        ClosureSpec.from_mapping({"actuated": ["a"], "closure": [{"name": "c", "kind": "3d", "frame1": "a"}]})
    with pytest.raises(ParameterError, match="actuated"):
        ClosureSpec.from_mapping({"closure": []})


def test_closures_file_parses():
    """The shipped closures file names the two closures and the actuators."""
    spec = ClosureSpec.from_toml(CLOSURES_PATH)
    assert [(c.frame1, c.frame2) for c in spec.closures] == [("leg1_tip", "platform_P1"), ("leg3_sleeve", "platform_P3")]


def test_mass_split_over_the_weld_does_not_change_dynamics(mech, paper_samples):
    """Moving the platform's inertia share between the welded bodies leaves the torques unchanged."""
    import rrc_rrs_pin.rrc_rrs.urdf as urdf_module
    from rrc_rrs_pin.rrc_rrs import dynamics
    from rrc_rrs_pin.rrc_rrs.model import rrc_rrs_mechanism

    reference = dynamics.driving_torques(mech, paper_samples).tau
    share = urdf_module.PLATFORM_MASS_SHARE_ON_LEG3
    try:
        urdf_module.PLATFORM_MASS_SHARE_ON_LEG3 = 0.2
        other = rrc_rrs_mechanism(mech.params)
    finally:
        urdf_module.PLATFORM_MASS_SHARE_ON_LEG3 = share
    assert other.model.inertias[other.model.getJointId("leg3_roll")].mass == pytest.approx(0.2 * 8.5)
    tau = dynamics.driving_torques(other, paper_samples).tau
    assert np.abs(tau - reference).max() < 1e-10 * np.abs(reference).max()


def test_rank_and_mobility_reported(mech, paper_samples):
    """Closure rank 7 of 9 rows, so mobility nv - rank = 3 (see also test_kinematics)."""
    from rrc_rrs_pin.rrc_rrs.kinematics import inverse_kinematics

    q = inverse_kinematics(mech, paper_samples.pose[50]).q
    J = closedloop.closure_jacobian(mech, mech.create_data(), q)
    assert closedloop.numerical_rank(J) == 7
    assert mech.model.nv - closedloop.numerical_rank(J) == 3


def test_mobility_report_of_both_mechanisms(mech):
    """The report gives 10/10, 9 rows of rank 7, mobility 3; the welded xArm7 has mobility 1."""
    from rrc_rrs_pin.rrc_rrs.kinematics import CENTRE_POSE, inverse_kinematics
    from .models.welded_arm import welded_arm

    report = closedloop.mobility_report(mech, inverse_kinematics(mech, CENTRE_POSE).q)
    assert (report.nq, report.nv, report.rows, report.rank, report.mobility) == (10, 10, 9, 7, 3)
    assert "mobility 3" in str(report)
    arm, q0 = welded_arm()
    assert closedloop.mobility_report(arm, q0).mobility == 1


def test_generator_script_writes_the_committed_file(tmp_path):
    """scripts/generate_urdf.py writes a file identical to the committed urdf/rrc_rrs.urdf."""
    import os
    import subprocess
    import sys

    repo = URDF_PATH.parents[1]
    out = tmp_path / "rrc_rrs.urdf"
    result = subprocess.run(
        [sys.executable, str(repo / "scripts/generate_urdf.py"), "--out", str(out)],
        capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=str(repo)), timeout=120,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert out.read_text() == URDF_PATH.read_text()


def test_model_warns_about_the_papers_unrealisable_platform_inertia(caplog):
    """Building the paper's model logs a warning (not an error) about Jx + Jy < Jz; a realisable inertia does not."""
    import logging

    from rrc_rrs_pin.rrc_rrs.model import load_mechanism

    with caplog.at_level(logging.WARNING, logger="rrc_rrs_pin.rrc_rrs.model"):
        load_mechanism()
    assert any("triangle inequality" in r.message and r.levelno == logging.WARNING for r in caplog.records)
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="rrc_rrs_pin.rrc_rrs.model"):
        load_mechanism(Parameters(Jz=0.16))
    assert not caplog.records
