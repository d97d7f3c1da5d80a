"""``rrc-rrs-pin show``: any mechanism from the command line, its written motion, its errors, and its page.

Every run is a subprocess of the real command. The written motion is checked
by routes that do not go through the command's own closure code: Pinocchio's
frame placements for the five-bar's pin, MuJoCo's own equality rows
(``efc_pos``) for the MJCF delta, and, in headless Chromium, the page's node
positions against ``pin.updateGeometryPlacements`` at the same sample.
"""

import json
import os
import signal
import socket
import subprocess
import sys
import urllib.request
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from rrc_rrs_pin import closedloop
from rrc_rrs_pin.outputs import read_csv
from rrc_rrs_pin.viz import DEFAULT_ROOT_NODE

from . import browser
from .models import mjcf_models

REPO = Path(__file__).resolve().parents[1]
FIVE_BAR = [str(REPO / "examples/five_bar/five_bar.urdf"), str(REPO / "examples/five_bar/five_bar.closures.toml")]
START = "1.9198621771937625,1.2217304763960306"  # 110 and 70 degrees: an assembly (at 0, 0 the five-bar has none)
CLOSURE_TOLERANCE = 1e-8  # [m]: the simulation projects at 1 % of its atol
POSITION_TOLERANCE = 1e-6  # [m]: the page stores float32 keyframes


def show(*args, cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.run([sys.executable, "-m", "rrc_rrs_pin", "show", *map(str, args)],
                          capture_output=True, text=True, timeout=120, env=env, cwd=cwd)  # fmt: skip


def written(out: Path) -> tuple[dict, dict]:
    return read_csv(out / "motion.csv"), json.loads((out / "summary.json").read_text())


def tip_gap(mech, row: dict, k: int) -> float:
    """|left_tip - right_tip| [m] at sample k, from Pinocchio's frame placements."""
    q = np.array([row[mech.model.names[j]][k] for j in range(1, mech.model.njoints)])
    data = mech.model.createData()
    pin.framesForwardKinematics(mech.model, data, q)
    return float(np.linalg.norm(data.oMf[mech.frame_id("left_tip")].translation - data.oMf[mech.frame_id("right_tip")].translation))


@pytest.fixture(scope="module")
def five_bar():
    return closedloop.load_mechanism(*FIVE_BAR)


def test_five_bar_passive_simulation_is_written_on_the_closure(five_bar, tmp_path):
    result = show(*FIVE_BAR, "--start", START, "--simulate", 0.2, "--dt", 0.01, "--no-viz", "--out", "o", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert result.stdout.splitlines() == ["wrote o/motion.csv", "wrote o/summary.json"]
    motion, summary = written(tmp_path / "o")
    assert list(motion) == ["t", "left_motor", "left_elbow", "right_motor", "right_elbow"]
    np.testing.assert_allclose(motion["t"], 0.01 * np.arange(21), atol=1e-12)  # duration / dt + 1 rows
    np.testing.assert_allclose([motion["left_motor"][0], motion["right_motor"][0]], [float(x) for x in START.split(",")], atol=0)
    assert max(tip_gap(five_bar, motion, k) for k in range(21)) < CLOSURE_TOLERANCE
    assert abs(motion["left_motor"][-1] - motion["left_motor"][0]) > 1e-3, "a passive five-bar falls"
    assert summary["samples"] == 21 and summary["closure_drift"] < CLOSURE_TOLERANCE
    assert summary["mechanism"]["actuated"] == ["left_motor", "right_motor"]
    assert (summary["mechanism"]["nq"], summary["mechanism"]["nv"]) == (4, 4)


def test_hold_keeps_the_actuators_nearer_their_start_than_passive(tmp_path):
    sag = {}
    for name, extra in (("passive", []), ("hold", ["--hold"])):
        result = show(*FIVE_BAR, "--start", START, "--simulate", 0.2, *extra, "--no-viz", "--out", name, cwd=tmp_path)
        assert result.returncode == 0, result.stderr
        motion, summary = written(tmp_path / name)
        sag[name] = np.abs(motion["left_motor"] - motion["left_motor"][0]).max()
    assert "Kp" in summary and summary["Kp"][0] > 0 and "hold gains: Kp" in result.stdout
    assert sag["hold"] < 0.5 * sag["passive"], sag


def test_mjcf_delta_simulation_satisfies_mujocos_own_equalities(tmp_path):
    path = mjcf_models.write("delta", tmp_path)
    result = show(path, "--simulate", 0.2, "--dt", 0.01, "--no-viz", "--out", "o", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    motion, summary = written(tmp_path / "o")
    table = np.column_stack(list(motion.values()))
    assert table.shape[0] == 21 and summary["samples"] == 21
    mech = closedloop.load_mechanism(path, visuals=False)
    m = mech.mujoco_coordinates.model
    d = mujoco.MjData(m)
    worst = 0.0
    for q in table[:, 1:]:
        d.qpos[:] = mech.mujoco_coordinates.qpos(q)
        mujoco.mj_forward(m, d)
        rows = d.efc_type[: d.nefc] == mujoco.mjtConstraint.mjCNSTR_EQUALITY
        assert rows.sum() == 15  # five connects, 3 rows each
        worst = max(worst, np.abs(d.efc_pos[: d.nefc][rows]).max())
    print(f"delta: MuJoCo's equality residual along the written motion {worst:.1e} m")
    assert worst < CLOSURE_TOLERANCE and summary["closure_drift"] < CLOSURE_TOLERANCE
    assert np.ptp(table[:, 1:], axis=0).max() > 1e-3, "a passive delta falls"


def test_theta_csv_is_followed_sample_by_sample(five_bar, tmp_path):
    theta = np.array([[1.92, 1.22], [1.95, 1.20], [1.98, 1.18]])
    (tmp_path / "theta.csv").write_text("t,left_motor,right_motor\n" + "".join(f"{0.1 * k},{a},{b}\n" for k, (a, b) in enumerate(theta)))
    result = show(*FIVE_BAR, "--theta", "theta.csv", "--no-viz", "--out", "o", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    motion, summary = written(tmp_path / "o")
    np.testing.assert_array_equal(np.column_stack([motion["left_motor"], motion["right_motor"]]), theta)
    assert max(tip_gap(five_bar, motion, k) for k in range(3)) < 1e-10
    assert motion["left_elbow"][0] < 0 < motion["right_elbow"][0]  # one branch throughout (elbows out)
    assert summary["motion"] == "given actuator trajectory" and summary["samples"] == 3


@pytest.mark.parametrize(
    "case, csv, extra, words",
    [
        ("missing file", None, ["missing.urdf", FIVE_BAR[1]], "cannot read URDF missing.urdf"),
        ("bad CSV", "t,left_motor,right_motor\n0,1.92,oops\n", [], "not a float"),
        ("wrong width", "t,left_motor\n0,1.92\n", [], "expected t and 2 actuator columns"),
        ("unreachable", "t,left_motor,right_motor\n0,1.92,1.22\n0.1,3.14,0\n", [], "--theta row 2 at t = 0.1 s"),
        ("no assembly at 0", None, FIVE_BAR, "the start without --start"),
    ],
)
def test_bad_input_is_one_line_exit_2_and_writes_nothing(case, csv, extra, words, tmp_path):
    if csv is not None:
        (tmp_path / "theta.csv").write_text(csv)
        extra = [*FIVE_BAR, "--theta", "theta.csv"]
    result = show(*extra, "--no-viz", "--out", "o", cwd=tmp_path)
    assert result.returncode == 2, (case, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rrc-rrs-pin show: error: ") and words in lines[0], lines
    assert not (tmp_path / "o").exists()


def expected_placements(mech, visuals, q) -> dict[str, np.ndarray]:
    data, gdata = mech.model.createData(), visuals.createData()
    pin.forwardKinematics(mech.model, data, q)
    pin.updateGeometryPlacements(mech.model, data, visuals, gdata)
    return {g.name: gdata.oMg[i].translation.copy() for i, g in enumerate(visuals.geometryObjects)}


def test_pages_scrub_to_pinocchios_placements(five_bar, tmp_path):
    """The five-bar's own visuals and the MJCF delta's stand-in shapes, scrubbed in headless Chromium, sit where Pinocchio puts them."""
    from rrc_rrs_pin.cli.show import visual_model

    browser.require_chromium()
    delta = mjcf_models.write("delta", tmp_path)
    pages = {}
    for name, files in (("five_bar", FIVE_BAR), ("delta", [delta])):
        result = show(*files, *(["--start", START] if name == "five_bar" else []), "--simulate", 0.2, "--dt", 0.02,
                      "--html", f"{name}.html", "--no-viz", "--out", name, cwd=tmp_path)  # fmt: skip
        assert result.returncode == 0, result.stderr
        mech = five_bar if name == "five_bar" else closedloop.load_mechanism(delta)
        pages[name] = (mech, visual_model(mech), np.column_stack(list(read_csv(tmp_path / name / "motion.csv").values())))
    assert pages["delta"][1].ngeoms > 0 and pages["delta"][0].visual_model.ngeoms == 0  # stand-in shapes
    k = 6  # t = 0.12 s, on the 0.02 s frame grid
    with browser.chromium_driver(tmp_path) as driver:
        for name, (mech, visuals, table) in pages.items():
            browser.open_page(driver, (tmp_path / f"{name}.html").as_uri())
            assert browser.wait_for_animation(driver) == pytest.approx(0.2)
            assert browser.scrub(driver, table[k, 0]) == pytest.approx(table[k, 0])
            expected = expected_placements(mech, visuals, table[k, 1:])
            start = expected_placements(mech, visuals, table[0, 1:])
            error = max(np.abs(browser.node_world_position(driver, f"/meshcat/{DEFAULT_ROOT_NODE}/visuals/{g}") - p).max()
                        for g, p in expected.items())  # fmt: skip
            moved = max(np.linalg.norm(p - start[g]) for g, p in expected.items())
            print(f"{name}: {len(expected)} visuals, page vs Pinocchio at t = {table[k, 0]:g} s: {error:.1e} m (moved {moved:.1e} m)")
            assert error < POSITION_TOLERANCE
            assert moved > 100 * POSITION_TOLERANCE  # not vacuous: the scrubbed instant differs from the start


@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 0), (signal.SIGTERM, 128 + signal.SIGTERM)])
def test_live_page_is_served_on_loopback_until_stopped(signum, code, tmp_path):
    """The live page answers on 127.0.0.1 at --port; Ctrl-C is the normal stop (exit 0), SIGTERM exits 143."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = dict(os.environ, PYTHONPATH=str(REPO), PYTHONUNBUFFERED="1")
    process = subprocess.Popen([sys.executable, "-m", "rrc_rrs_pin", "show", *FIVE_BAR, "--start", START, "--simulate", "0.2",
                                "--port", str(port), "--out", "o"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True, env=env, cwd=tmp_path)  # fmt: skip
    try:
        lines = [process.stdout.readline() for _ in range(3)]
        assert lines[2].startswith(f"meshcat: http://127.0.0.1:{port}/static/"), (lines, process.stderr.read() if process.poll() is not None else "")
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/static/", timeout=10) as page:
            assert page.status == 200 and b"meshcat" in page.read().lower()
        process.send_signal(signum)
        stdout, stderr = process.communicate(timeout=30)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == code, stderr
    assert "Traceback" not in stderr and (tmp_path / "o" / "motion.csv").exists()
    if signum == signal.SIGINT:
        assert "stopped" in stdout
    else:
        assert stderr.strip() == "rrc-rrs-pin show: stopped by signal SIGTERM"


def test_skeleton_capsules_join_each_joint_to_its_children(five_bar):
    """Each capsule's two ends, in Pinocchio's world placement, are its parent joint's origin and its child's (or closure frame's)."""
    from rrc_rrs_pin.viz import skeleton_visuals

    model = five_bar.model
    q = np.array([1.9, -1.1, 1.2, 1.1])
    ends = [f for pair in five_bar.frame_pairs for f in pair]
    visuals = skeleton_visuals(model, ends)
    data, gdata = model.createData(), visuals.createData()
    pin.framesForwardKinematics(model, data, q)
    pin.updateGeometryPlacements(model, data, visuals, gdata)
    points = {model.names[j]: data.oMi[j].translation for j in range(model.njoints)}
    points |= {model.frames[f].name: data.oMf[f].translation for f in ends}
    capsules = [(g, gdata.oMg[i]) for i, g in enumerate(visuals.geometryObjects) if g.name.startswith("link_")]
    assert len(capsules) == 4 + 2  # two roots and two elbows from their motors, one tip on each elbow
    for g, placement in capsules:
        half = placement.rotation[:, 2] * g.geometry.halfLength
        parent = model.names[g.parentJoint]
        child = g.name[len(f"link_{parent}_"):]
        found = sorted([placement.translation - half, placement.translation + half], key=lambda p: np.linalg.norm(p - points[parent]))
        np.testing.assert_allclose(found[0], points[parent], atol=1e-12)
        np.testing.assert_allclose(found[1], points[child], atol=1e-12)
    spheres = [g for g in visuals.geometryObjects if g.name.startswith("joint_")]
    assert [g.parentJoint for g in spheres] == list(range(1, model.njoints))
