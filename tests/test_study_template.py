"""Parameterised mechanisms (closedloop._template): the shipped templates, the mass rule, and bad templates."""

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from rrc_rrs_pin import closedloop
from rrc_rrs_pin.closedloop._template import Template, load_template, render_template
from tests.models.mechanisms import delta

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
FIVE_BAR = EXAMPLES / "five_bar" / "five_bar.template.toml"
DELTA = EXAMPLES / "delta" / "delta.template.toml"

EXACT = 1e-15
"""Frame positions from the same numbers by two routes: rounding only [m]."""


def test_five_bar_template_at_its_defaults_is_the_shipped_urdf():
    """Every body inertia and joint placement of the template's default design equals five_bar.urdf's, bit for bit."""
    a = load_template(FIVE_BAR).load()
    b = closedloop.load_mechanism(EXAMPLES / "five_bar" / "five_bar.urdf", EXAMPLES / "five_bar" / "five_bar.closures.toml", visuals=False)
    assert a.model.njoints == b.model.njoints
    for k in range(1, a.model.njoints):
        assert np.array_equal(a.model.inertias[k].toDynamicParameters(), b.model.inertias[k].toDynamicParameters())
        assert a.model.jointPlacements[k] == b.model.jointPlacements[k]


def test_delta_template_at_its_defaults_is_the_test_delta(tmp_path):
    """The delta template closes every loop at neutral, and its frames sit where tests/models' delta puts them."""
    mech = load_template(DELTA).load()
    q = pin.neutral(mech.model)
    assert np.linalg.norm(closedloop.closure_residual(mech, mech.create_data(), q)) < 1e-12
    urdf, closures = delta().write(tmp_path)
    ref = closedloop.load_mechanism(urdf, closures, visuals=False)
    data, ref_data = mech.create_data(), ref.create_data()
    pin.framesForwardKinematics(mech.model, data, q)
    pin.framesForwardKinematics(ref.model, ref_data, pin.neutral(ref.model))
    shared = [f.name for f in ref.model.frames if mech.model.existFrame(f.name)]
    assert len(shared) >= 40
    for name in shared:
        np.testing.assert_allclose(data.oMf[mech.model.getFrameId(name)].translation,
                                   ref_data.oMf[ref.model.getFrameId(name)].translation, rtol=0, atol=EXACT)  # fmt: skip
    assert closedloop.mobility_report(mech, q).mobility == 9  # 3 actuated + 6 rod spins


def test_mass_rule_mass_follows_length_inertia_its_cube():
    """Scaling l1 by 1.4 scales the crank's mass by 1.4 and its inertia by 1.4^3; the distal link keeps its own."""
    template = load_template(FIVE_BAR)
    base, longer = template.load(), template.load({"l1": 0.35})
    crank, distal = base.model.getJointId("left_motor"), base.model.getJointId("left_elbow")
    ratio = 0.35 / 0.25
    assert longer.model.inertias[crank].mass == pytest.approx(ratio * base.model.inertias[crank].mass, rel=1e-14)
    assert longer.model.inertias[crank].inertia[1, 1] == pytest.approx(ratio**3 * base.model.inertias[crank].inertia[1, 1], rel=1e-14)
    assert longer.model.inertias[distal].mass == base.model.inertias[distal].mass
    assert longer.model.jointPlacements[distal].translation[0] == pytest.approx(0.35, abs=1e-15)


def test_unknown_or_missing_placeholder_is_one_line():
    """A placeholder with no value, or a malformed one, names the line and the closest valid name."""
    with pytest.raises(closedloop.ParameterError, match=r"t.urdf line 2: \$\{l3\} has no value: unknown placeholder 'l3'; did you mean"):
        render_template("<robot>\n<origin xyz='${l3} 0 0'/>", {"l1": 1.0, "l2": 2.0}, source="t.urdf")
    with pytest.raises(closedloop.ParameterError, match=r"line 1: '\$\{l1 / 2\}' is not a placeholder"):
        render_template("${l1 / 2}", {"l1": 1.0}, source="t.urdf")
    assert render_template("a ${l1} b", {"l1": 0.1}) == "a 0.1 b"


def test_unknown_parameter_or_out_of_bounds_is_refused():
    """An override the template does not declare, or one outside its bounds, is refused naming the value and the limit."""
    template = load_template(FIVE_BAR)
    with pytest.raises(closedloop.ParameterError, match=r"template 'five_bar': unknown parameter 'l3'; did you mean 'l2'"):
        template.values({"l3": 0.2})
    with pytest.raises(closedloop.ParameterError, match=r"parameter l1 = 0.5 is outside its bounds \[0.12, 0.4\] m"):
        template.values({"l1": 0.5})


def test_bad_template_file(tmp_path):
    """A template key, derived expression or mass rule that cannot be used is refused in one line naming the file and key."""
    path = tmp_path / "bad.template.toml"
    path.write_text('urdf = "x.urdf.in"\nclosures = "x.toml"\n[parameters]\nl = { default = 1.0, bounds = [0.5, 2.0] }\n'
                    '[derived]\nh = "l / 2 + import_(1)"\n')  # fmt: skip
    with pytest.raises(closedloop.ParameterError, match=r"\[derived\] h: 'l / 2 \+ import_\(1\)' uses 'import_\(1\)'"):
        Template.from_file(path)
    path.write_text('urdf = "x.urdf.in"\nclosures = "x.toml"\n[parameters]\nl = { default = 1.0 }\n[masses]\nm = { value = 1.0, law = "length", follows = "k" }\n')
    with pytest.raises(closedloop.ParameterError, match=r"\[masses\] m: follows unknown parameter 'k'"):
        Template.from_file(path)
    path.write_text('urdf = "x.urdf.in"\nclosures = "x.toml"\nparameter = 1\n')
    with pytest.raises(closedloop.ParameterError, match=r"unknown key 'parameter'; did you mean 'parameters'"):
        Template.from_file(path)


def test_the_papers_template_name_keeps_the_closed_form_study(tmp_path):
    """[mechanism] template = "rrc_rrs" reads the file as today's 2-RRC/1-RRS study: the same design, the same record."""
    from rrc_rrs_pin.study import DesignProblem, load_study
    from rrc_rrs_pin.study._verbs import _load

    body = '[run]\nsamples = 201\n[workspace]\npoints = [7, 7, 3]\n[study]\ndesigns = 2\n[study.bounds]\nl21 = [0.18, 0.22]\n'
    (tmp_path / "plain.toml").write_text(body)
    (tmp_path / "named.toml").write_text('[mechanism]\ntemplate = "rrc_rrs"\n' + body)
    plain, named = load_study(tmp_path / "plain.toml"), _load(tmp_path / "named.toml")
    assert type(named) is type(plain)
    a = DesignProblem.from_study(plain).evaluate({"l21": 0.2}).record(0)
    b = DesignProblem.from_study(named).evaluate({"l21": 0.2}).record(0)
    assert a == b and a["status"] == "ok"


def test_joint_space_trajectory_of_a_template(tmp_path):
    """A joint-space cycloid of the five-bar's motors evaluates through the generic route: torques equal
    trajectory_inverse_dynamics' on the same motion, and the margin is the least kappa at its samples."""
    import tomllib

    from rrc_rrs_pin.closedloop._trajectory import Cycloid
    from rrc_rrs_pin.study._template_design import TemplateProblem
    from rrc_rrs_pin.study._template_spec import load_template_study
    from rrc_rrs_pin.study._toml import tables_toml

    data = tomllib.loads((Path(__file__).resolve().parents[1] / "rrc_rrs_pin" / "configs" / "studies" / "five_bar.toml").read_text())
    data["trajectory"] = {"space": "joint", "start": [1.92, 1.22], "end": [2.02, 1.32], "duration": 1.0, "samples": 21}
    data["workspace"]["points"] = [5, 5]
    path = tmp_path / "joint.toml"
    path.write_text(tables_toml(data))
    problem = TemplateProblem(load_template_study(path))
    result = problem.evaluate({})
    assert result.status == "ok", result.error
    design = problem.build({})
    t = np.linspace(0.0, 1.0, 21)
    theta, theta_dot, theta_ddot = Cycloid([1.92, 1.22], [2.02, 1.32], 1.0).sample(t)
    joint = closedloop.trajectory_inverse_dynamics(design.mech, theta, theta_dot, theta_ddot, design.mapper.home)
    assert result.metrics["peak_tau"] == pytest.approx(np.abs(joint.tau).max(), rel=1e-12)
    kappa = [design.kin.indices(q).conditioning for q in joint.q]
    assert result.metrics["margin"] == pytest.approx(min(kappa), rel=1e-12)


BATCHED_TORQUE = 1e-12
"""The batched route against the per-sample one, relative to the largest torque: rounding only (one uses crba for
M N, the other a gravity-free rnea) [-]."""


@pytest.mark.parametrize("name", ["five_bar", "delta"])
def test_trajectory_dynamics_is_the_per_sample_inverse_dynamics(name):
    """The template evaluation's batched torques (one DynamicsWorkspace per design) equal the per-sample
    closedloop.inverse_dynamics on the study's task-space motion; the delta's spinning rods exercise the
    internal-mode correction of a."""
    from rrc_rrs_pin.closedloop._trajectory import Cycloid, task_motion
    from rrc_rrs_pin.study._template_design import TemplateProblem, trajectory_dynamics
    from rrc_rrs_pin.study._template_spec import load_template_study

    study = load_template_study(Path(__file__).resolve().parents[1] / "rrc_rrs_pin" / "configs" / "studies" / f"{name}.toml")
    design = TemplateProblem(study).build({})
    spec = study.trajectory
    t = np.linspace(0.0, spec.duration, spec.samples)
    motion = task_motion(design.kin, Cycloid(spec.start, spec.end, spec.duration), t, design.mapper.home)
    reference = closedloop.inverse_dynamics(design.mech, motion.q, motion.v, motion.a)
    tau = trajectory_dynamics(design.mech, motion.q, motion.v, motion.a, design.workspace)
    assert (reference.internal_modes > 0) == (name == "delta")
    np.testing.assert_allclose(tau, reference.tau, rtol=0, atol=BATCHED_TORQUE * np.abs(reference.tau).max())
    assert np.abs(reference.tau).max() > 0.1
