"""Workspace and singularity maps: classes against Pinocchio's closure residual, the direct-singularity
locus against a finite-difference Jacobian of FK, the map's dynamics against independent routes, the
point cloud in the static HTML, and the CLI."""

import base64
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import umsgpack
from scipy.optimize import least_squares

from rrc_rrs_pin import closedloop
from rrc_rrs_pin.rrc_rrs import dynamics, kinematics
from rrc_rrs_pin.rrc_rrs.model import rrc_rrs_mechanism
from rrc_rrs_pin.rrc_rrs.parameters import Parameters
from rrc_rrs_pin.study import SerialExecutor, classify, largest_centred_box, load_study, pose_map, workspace_maps
from rrc_rrs_pin.study._cloud import CLOUD_NODE, add_workspace_clouds
from rrc_rrs_pin.rrc_rrs.trajectory import PoseSamples
from rrc_rrs_pin.rrc_rrs.working_modes import PAPER_MODE, WorkingMode

ROOT = Path(__file__).resolve().parents[1]

CLOSED = 1e-10
"""Closure residual of a reachable pose's IK configuration [m, rad]: rounding only."""

OPEN = 1e-5
"""Least closure-plus-pose residual of an unreachable pose: the points tested lie >= BOUNDARY beyond reach."""

BOUNDARY = 2e-3
"""Poses closer than this to a leg's reach limit are left out: there the least residual is as small as the gap [m]."""

FD_STEP = 1e-6
"""Central-difference step in theta [rad]; truncation error ~1e-12, rounding ~1e-13 / 1e-6."""

FD_RELATIVE = 1e-5
"""Agreement of det(dx/dtheta) by finite differences of FK with the closed form [-]."""

SMALL_STUDY = """
[run]
samples = 101
[workspace]
x = [-0.25, 0.25]
z = [0.0, 0.45]
gamma = [-0.5, 0.5]
points = [9, 8, 3]
slices = [0.0]
modes = ["RRR", "LRR"]
"""


def _pose_residual(mech, pose):
    """Residual of the closures and of the platform pose, as a function of the whole tree q (Pinocchio FK)."""
    data = mech.create_data()
    frame = mech.frame_id("platform")

    def residual(q):
        r = closedloop.closure_residual(mech, data, q)
        pin.framesForwardKinematics(mech.model, data, q)
        oMp = data.oMf[frame]
        R = oMp.rotation
        return np.concatenate([r, oMp.translation - [pose[0], 0.0, pose[1]], [np.arctan2(R[2, 1], R[1, 1]) - pose[2]]])

    return residual


@pytest.mark.parametrize("params", [Parameters(), Parameters(l12=0.12, l22=0.15)], ids=["paper", "unequal-links"])
def test_reachability_agrees_with_pinocchio_closure_residual(params, rng):
    """Reachable grid poses close every loop in Pinocchio's FK of their IK q; unreachable ones admit no closed q."""
    mech = rrc_rrs_mechanism(params)
    spec = load_study_text(SMALL_STUDY).workspace
    poses = spec.poses()
    klass, margin, ind = classify(params, poses, PAPER_MODE, spec.singular_tolerance)
    clear = np.abs(np.min(ind.reach_margin, axis=1)) > BOUNDARY
    picked = rng.choice(np.flatnonzero(clear), size=24, replace=False)
    start = kinematics.inverse_kinematics(mech, kinematics.CENTRE_POSE).q
    seen = set()
    for k in picked:
        pose = poses[k]
        residual = _pose_residual(mech, pose)
        if ind.reachable[k]:
            q = kinematics.inverse_kinematics(mech, pose).q
            assert np.linalg.norm(residual(q)) < CLOSED
        else:
            best = least_squares(residual, start, xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=4000).fun
            assert np.linalg.norm(best) > OPEN, f"pose {pose} classed unreachable ({klass[k]}) but closes"
        seen.add(bool(ind.reachable[k]))
    assert seen == {True, False}


def test_folded_and_stretched_legs_are_named():
    """With l12 < l11 leg 1 cannot fold onto B1: poses at B1 are 'leg 1 folded', far ones 'leg 1 stretched'."""
    params = Parameters(l12=0.12)
    near_b1 = [params.b1 - params.b3, 0.01, 0.0]  # leg 1's target 0.01 m from B1, inside its 0.08 m hole
    far = [0.0, 0.60, 0.0]
    klass, _, ind = classify(params, np.array([near_b1, far]), PAPER_MODE, 0.05)
    assert list(klass) == [2, 1]  # CLASSES: 1 "leg 1 stretched", 2 "leg 1 folded"
    assert np.isclose(-ind.reach_margin[0, 0], (params.l11 - params.l12) - 0.01)


def _fk_pose_jacobian(mech, pose, mode):
    """dx/dtheta by central differences of Pinocchio-based forward kinematics (Newton on the closures)."""
    theta = kinematics.inverse_kinematics(mech, pose, mode).theta
    K = np.empty((3, 3))
    for j in range(3):
        step = np.zeros(3)
        step[j] = FD_STEP
        plus = kinematics.forward_kinematics(mech, theta + step, mode, guess=pose).pose
        minus = kinematics.forward_kinematics(mech, theta - step, mode, guess=pose).pose
        K[:, j] = (plus - minus) / (2 * FD_STEP)
    return K


def test_direct_singularity_locus_matches_finite_difference_fk(mech):
    """Along a line crossing det Jx = 0, 1/det(dx/dtheta) from FK differences changes sign where the map's det does."""
    params = mech.params
    x = np.linspace(0.12, 0.30, 10)
    poses = np.column_stack([x, np.full_like(x, 0.22), np.full_like(x, 0.1)])
    _, _, ind = classify(params, poses, PAPER_MODE, 0.05)
    assert np.all(ind.reachable)
    assert np.any(np.diff(np.sign(ind.direct_det)) != 0), "the line must cross the locus"
    l1 = np.array([params.l11, params.l21, params.l31])
    inverse_det = np.array([1.0 / np.linalg.det(_fk_pose_jacobian(mech, p, PAPER_MODE)) for p in poses])
    # Jq theta_dot = Jx x_dot, so 1/det(dx/dtheta) = det Jx / det Jq = b4 direct_det / prod(l_i1 sin(alpha_i - theta_i)).
    expected = params.b4 * ind.direct_det / np.prod(l1 * ind.knee_sine, axis=1)
    np.testing.assert_allclose(inverse_det, expected, rtol=FD_RELATIVE, atol=1e-9)
    assert np.array_equal(np.sign(inverse_det), np.sign(ind.direct_det) * np.sign(np.prod(ind.knee_sine, axis=1)))


def test_map_gravity_torque_is_virtual_work_of_pinocchio_potential(mech, rng):
    """tau_g on the map = K^T dV/dx, V from pin.computePotentialEnergy at the IK q, differentiated numerically."""
    spec = load_study_text(SMALL_STUDY).workspace
    poses = np.array([[0.0, 0.24, 0.0], [0.05, 0.2, -0.15], [-0.06, 0.3, 0.12]])
    m = pose_map(mech, poses, PAPER_MODE, spec)
    assert np.all(m.regular)
    data = mech.create_data()

    def V(x):
        return pin.computePotentialEnergy(mech.model, data, kinematics.inverse_kinematics(mech, x).q)

    h = 1e-6
    for pose, tau in zip(poses, m.gravity_torque):
        grad = np.array([(V(pose + h * e) - V(pose - h * e)) / (2 * h) for e in np.eye(3)])
        K = kinematics.pose_jacobian(mech.params, pose)
        np.testing.assert_allclose(tau, K.T @ grad, rtol=1e-6, atol=1e-7)


def test_peak_torque_under_envelope_is_the_worst_vertex(mech):
    """The map's peak |tau_i| equals the largest |tau_i| over the 8 corners of the acceleration box (tau is affine in it)."""
    spec = load_study_text(SMALL_STUDY).workspace
    pose = np.array([[0.02, 0.25, 0.05]])
    m = pose_map(mech, pose, PAPER_MODE, spec)
    corners = np.array(np.meshgrid(*[[-a, a] for a in spec.acceleration], indexing="ij")).reshape(3, -1).T
    n = len(corners)
    samples = PoseSamples(np.zeros(n), np.repeat(pose, n, axis=0), np.zeros((n, 3)), corners)
    tau = dynamics.driving_torques(mech, samples).tau
    np.testing.assert_allclose(m.peak_torque[0], np.abs(tau).max(axis=0), rtol=1e-12)


def test_map_inertia_eigenvalues_match_the_papers_lagrangian(mech, rng):
    """The eigenvalues of J-hat on the map equal those of Eq. 25's closed form (lagrange), in every working mode."""
    from tests.oracles import lagrange

    spec = load_study_text(SMALL_STUDY).workspace
    poses = np.array([[0.0, 0.24, 0.0], [0.04, 0.2, -0.1], [-0.05, 0.28, 0.15]])
    for mode in spec.modes:
        m = pose_map(mech, poses, mode, spec)
        assert np.all(m.regular)
        expected = np.linalg.eigvalsh(lagrange.lagrangian_inertia(mech.params, poses, mode))
        np.testing.assert_allclose(m.inertia_eigenvalues, expected, rtol=1e-9)


def test_largest_centred_box_holds_only_good_poses_and_is_maximal(rng):
    """No bad grid pose lies inside the box, and a bad one lies on its boundary unless the grid's edge limits it."""
    axes = [np.linspace(-1, 1, 11)] * 3
    poses = np.column_stack([a.ravel() for a in np.meshgrid(*axes, indexing="ij")])
    good = rng.random(len(poses)) > 0.03
    bounds = np.array([[-1.0, 1.0]] * 3)
    box = largest_centred_box(poses, good, np.zeros(3), bounds)
    u = np.max(np.abs(poses) / np.array(box["half_width"]), axis=1) if box["scale"] > 0 else np.full(len(poses), np.inf)
    assert np.all(good[u < 1.0 - 1e-12])
    assert box["limited_by_grid"] or np.any(~good[np.isclose(u, 1.0)])


def test_point_cloud_in_static_html(mech, tmp_path):
    """workspace.html carries one point cloud per mode, at (x_p, b4 gamma, z_p) of exactly the regular poses."""
    from rrc_rrs_pin.viz import MechanismViewer

    spec = load_study_text(SMALL_STUDY).workspace
    maps = {m.name: pose_map(mech, spec.poses(), m, spec, dynamics_too=False) for m in spec.modes}
    with MechanismViewer(mech.model, mech.visual_model) as viewer:
        add_workspace_clouds(viewer, maps, mech.params.b4)
        html = viewer.static_html(tmp_path / "workspace.html").read_text()
    commands = []
    for blob in re.findall(r'base64,([^"]+)"', html):
        try:
            commands.append(umsgpack.unpackb(base64.b64decode(blob)))
        except umsgpack.DuplicateKeyException:
            pass  # a mesh's own buffers, which umsgpack refuses; the clouds decode and are counted below
    clouds = {c["path"]: c for c in commands if c["type"] == "set_object" and c["path"].startswith(CLOUD_NODE)}
    assert set(clouds) == {f"{CLOUD_NODE}/{name}" for name in maps}
    for name, m in maps.items():
        attributes = clouds[f"{CLOUD_NODE}/{name}"]["object"]["geometries"][0]["data"]["attributes"]
        points = np.frombuffer(attributes["position"]["array"].data, dtype=np.float32).reshape(-1, 3)
        p = m.poses[m.regular]
        np.testing.assert_allclose(points, np.column_stack([p[:, 0], mech.params.b4 * p[:, 2], p[:, 1]]), atol=1e-7)
        assert len(np.frombuffer(attributes["color"]["array"].data, dtype=np.float32)) == 3 * len(p)


def load_study_text(text, tmp=Path("/tmp")):
    """A study from TOML text, written to a private file."""
    import tempfile

    with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False, dir=tmp) as handle:
        handle.write(text)
    try:
        return load_study(handle.name)
    finally:
        Path(handle.name).unlink()


def test_workspace_summary_counts_every_pose_once(mech):
    """Per mode, the class counts add up to the grid, and the paper's trajectory stays reachable in RRR."""
    study = load_study_text(SMALL_STUDY)
    result = workspace_maps(study, SerialExecutor())
    n = len(study.workspace.poses())
    for name, mode in result.summary["modes"].items():
        assert sum(mode["classes"].values()) == n
        assert mode["regular_volume"] <= mode["reachable_volume"] <= result.summary["grid"]["box_volume"]
    assert result.summary["modes"]["RRR"]["trajectory"]["reachable"]
    assert set(result.arrays()) >= {"x_p", "z_p", "gamma", "RRR_klass", "LRR_peak_torque"}


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "rrc_rrs_pin.study", *args], cwd=ROOT, capture_output=True, text=True, timeout=120)


def test_cli_workspace_writes_maps_grid_summary_and_html(tmp_path):
    """The workspace verb exits 0 and writes the PNG slice, grid.npz, summary.json and the point-cloud HTML."""
    config = tmp_path / "ws.toml"
    config.write_text(SMALL_STUDY)
    out = tmp_path / "out"
    done = _cli("workspace", "--config", str(config), "--out", str(out), "--workers", "0", "--quiet")
    assert done.returncode == 0, done.stderr
    names = {p.name for p in out.iterdir()}
    assert names == {".rrc-rrs-pin-set.json", "map_gamma_p0.0deg.png", "grid.npz", "summary.json", "workspace.html"}
    assert set(json.loads((out / "summary.json").read_text())["modes"]) == {"RRR", "LRR"}
    assert np.load(out / "grid.npz")["RRR_klass"].shape == (9, 8, 3)


BAD_STUDIES = [
    ("[workspace]\npoints = [1, 8, 3]\n", "'points' must be 3 integers >= 2"),
    ("[workspace]\nmodes = [\"RXR\"]\n", "working mode 'RXR'"),
    ("[worksapce]\nx = [0, 1]\n", "did you mean 'workspace'?"),
    ("[workspace]\nsingular_tolerance = 1e-9\n", "'singular_tolerance' must be >= 1e-06"),
    ("[workspace]\nx = [0.2, -0.2]\n", "'x' must be [low, high] with low < high"),
]


@pytest.mark.parametrize("bad, message", BAD_STUDIES)
def test_bad_study_is_one_line_exit_2_and_no_output(tmp_path, capsys, bad, message):
    """A bad study file gives one line on stderr naming the key, exit code 2, and no output folder."""
    from rrc_rrs_pin.study import main

    config = tmp_path / "bad.toml"
    config.write_text(bad)
    assert main(["workspace", "--config", str(config), "--out", str(tmp_path / "out"), "--workers", "0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not (tmp_path / "out").exists()


def test_cli_subprocess_bad_study_exit_2(tmp_path):
    """The same through the real command: one line on stderr, no traceback, exit code 2."""
    config = tmp_path / "bad.toml"
    config.write_text(BAD_STUDIES[0][0])
    done = _cli("workspace", "--config", str(config), "--out", str(tmp_path / "out"), "--workers", "0")
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and "Traceback" not in done.stderr, done.stderr


LEAN_AGREEMENT = 1e-11
"""The two margin routes (atan2 IK and SVD-free law of cosines) differ by rounding only; sqrt(1 - c^2)
amplifies it near a stretched or folded leg, to ~1e-13 on these samples [-]."""


@pytest.mark.parametrize("params", [Parameters(), Parameters(l12=0.13, l22=0.25, b4=0.1)], ids=["paper", "unequal"])
def test_lean_margin_equals_the_indicator_margin_in_every_mode(params, rng):
    """The volumes' SVD-free margin (law of cosines) equals the one from singularity.indicators, reachable or not."""
    from rrc_rrs_pin.study._evaluate import lean_margin
    from rrc_rrs_pin.study import pose_margin

    poses = rng.uniform([-0.3, -0.05, -0.8], [0.3, 0.5, 0.8], (4000, 3))
    for mode in WorkingMode.all():
        reference = pose_margin(params, poses, mode)[0]
        assert np.any(reference < 0) and np.any(reference > 0.2)
        np.testing.assert_allclose(lean_margin(params, poses, mode), reference, rtol=0, atol=LEAN_AGREEMENT)
