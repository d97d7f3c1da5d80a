"""The CLI's meshcat page in a real headless Chromium, while the CLI animates; and its static HTML.

These open the page that ``python -m rrc_rrs_pin.run`` serves and the HTML
file its ``--html`` writes, and compare the scene with Pinocchio: every link
is there, and after scrubbing the recorded animation to a known instant the
platform sits where the closed-form IK and Pinocchio's FK put it.
"""

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yourdfpy

from rrc_rrs_pin.rrc_rrs import kinematics
from rrc_rrs_pin.resources import URDF_PATH
from rrc_rrs_pin.cli.run import ANIMATION_FRAME_INTERVAL
from rrc_rrs_pin.rrc_rrs.trajectory import CycloidTrajectory
from rrc_rrs_pin.viz import DEFAULT_ROOT_NODE

from . import browser

REPO = Path(__file__).resolve().parents[1]
POSITION_TOLERANCE = 1e-6  # [m]: the page stores float32 keyframes (~1e-8 m at this scale)
SCRUB_TIME = 7.0  # [s]: a known instant, on the animation's 0.02 s frame grid
STARTUP_TIMEOUT = 120.0  # [s]: the CLI computes the example before it serves the page


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def cli(tmp_path_factory):
    """The CLI, animating on a known port, with --html; stopped with Ctrl-C (SIGINT) at the end."""
    browser.require_chromium()
    out = tmp_path_factory.mktemp("cli")
    port = free_port()
    env = dict(os.environ, PYTHONPATH=str(REPO), PYTHONUNBUFFERED="1")
    process = subprocess.Popen(
        [sys.executable, "-m", "rrc_rrs_pin.run", "--quiet", "--out", str(out), "--html", str(out / "animation.html"), "--port", str(port)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=REPO,
    )  # fmt: skip
    url, lines, deadline = None, [], time.monotonic() + STARTUP_TIMEOUT
    while url is None and time.monotonic() < deadline:
        line = process.stdout.readline()
        if not line:
            break
        lines.append(line)
        if line.startswith("meshcat: "):
            url = line.split()[1]
    if url is None:
        process.kill()
        pytest.fail(f"the CLI printed no meshcat URL: {''.join(lines)} {process.stderr.read()}")
    yield {"process": process, "url": url, "out": out, "port": port, "stdout": lines}
    if process.poll() is None:
        process.kill()


def expected_visual_placements(mech, t: float) -> dict[str, pin.SE3]:
    """Each visual's world placement at time t, from the closed-form IK and Pinocchio's FK."""
    pose = CycloidTrajectory().sample([t]).pose[0]
    q = kinematics.inverse_kinematics(mech, pose).q
    data, gdata = mech.create_data(), mech.visual_model.createData()
    pin.forwardKinematics(mech.model, data, q)
    pin.updateGeometryPlacements(mech.model, data, mech.visual_model, gdata)
    return {g.name: gdata.oMg[i] for i, g in enumerate(mech.visual_model.geometryObjects)}


def node(name: str) -> str:
    return f"/meshcat/{DEFAULT_ROOT_NODE}/visuals/{name}"


def check_links(driver, mech) -> None:
    """Every URDF link with visuals (read independently by yourdfpy) has its geometries in the page.

    Pinocchio names a link's k-th visual "<link>_<k>".
    """
    names = [g.name for g in mech.visual_model.geometryObjects]
    browser.wait_for_geometry(driver, [node(n) for n in names])
    robot = yourdfpy.URDF.load(str(URDF_PATH), build_scene_graph=False, load_meshes=False)
    links = {name: len(link.visuals) for name, link in robot.link_map.items() if link.visuals}
    assert {"base", "leg1_link1", "leg1_link2", "leg2_link1", "leg2_link2", "leg3_link1", "leg3_link2", "platform"} <= set(links)
    expected = [node(f"{link}_{k}") for link, count in links.items() for k in range(count)]
    assert browser.missing_geometry(driver, expected) == []


def check_scrubbed(driver, mech, label: str) -> None:
    """Scrubbed to SCRUB_TIME, the platform and three leg parts sit where IK + Pinocchio FK put them."""
    duration = browser.wait_for_animation(driver)
    assert duration == pytest.approx(20.0, abs=ANIMATION_FRAME_INTERVAL)
    assert browser.scrub(driver, SCRUB_TIME) == pytest.approx(SCRUB_TIME)
    expected = expected_visual_placements(mech, SCRUB_TIME)
    for name in ("platform_0", "leg1_tip_0", "leg3_sleeve_0", "leg2_link2_0"):
        error = np.abs(browser.node_world_position(driver, node(name)) - expected[name].translation).max()
        print(f"{label}: {name} position error after scrubbing to {SCRUB_TIME} s: {error:.2e} m")
        assert error < POSITION_TOLERANCE
    # Not vacuous: at another instant the platform is elsewhere.
    other = expected_visual_placements(mech, 15.0)["platform_0"].translation
    assert np.linalg.norm(other - expected["platform_0"].translation) > 0.05


def test_served_page_follows_the_clis_live_animation(cli, mech, tmp_path):
    """While the CLI animates, the page has every link, and the platform is always at a trajectory pose."""
    t = np.arange(0.0, 20.0 + 1e-9, ANIMATION_FRAME_INTERVAL)
    path = np.array([expected_visual_placements(mech, tk)["platform_0"].translation for tk in t[::5]])
    with browser.chromium_driver(tmp_path) as driver:
        browser.open_page(driver, cli["url"])
        check_links(driver, mech)
        seen = []
        for _ in range(4):
            seen.append(browser.node_world_position(driver, node("platform_0")))
            time.sleep(0.7)
        shot = browser.save_screenshot(driver, tmp_path / "served.png")
    assert browser.screenshot_is_not_blank(shot)
    seen = np.array(seen)
    # Each seen position lies on the platform's path (checked against every 0.1 s; the path moves < 3 mm per 0.1 s).
    assert np.all(np.min(np.linalg.norm(seen[:, None, :] - path[None], axis=2), axis=1) < 3e-3)
    assert np.linalg.norm(seen[-1] - seen[0]) > 1e-4, "the platform did not move: no live animation"


def test_static_html_scrubs_to_the_pinocchio_pose_offline(cli, mech, tmp_path):
    """The --html file opens from file:// with no server: every link, and scrubbing matches Pinocchio."""
    html = cli["out"] / "animation.html"
    assert html.exists() and html.stat().st_size > 100_000
    with browser.chromium_driver(tmp_path) as driver:
        browser.open_page(driver, html.as_uri())
        check_links(driver, mech)
        check_scrubbed(driver, mech, "static")
        shot = browser.save_screenshot(driver, tmp_path / "static.png")
    assert browser.screenshot_is_not_blank(shot)


def test_library_viewer_page_scrubs_to_the_pinocchio_pose(mech, tmp_path):
    """A library viewer of the closed mechanism, animation recorded from the IK: scrubbing matches Pinocchio."""
    from rrc_rrs_pin.viz import MechanismViewer

    browser.require_chromium()
    t = np.arange(0.0, 20.0 + 1e-9, ANIMATION_FRAME_INTERVAL)
    qs = kinematics.inverse_kinematics(mech, CycloidTrajectory().sample(t).pose).q
    with MechanismViewer(mech.model, mech.visual_model, q=qs[0]) as viewer:
        viewer.record_animation(qs, ANIMATION_FRAME_INTERVAL)
        with browser.chromium_driver(tmp_path) as driver:
            browser.open_page(driver, viewer.url)
            check_links(driver, mech)
            check_scrubbed(driver, mech, "library")
            shot = browser.save_screenshot(driver, tmp_path / "library.png")
    assert browser.screenshot_is_not_blank(shot)


def test_ctrl_c_stops_the_server_and_exits_0(cli):
    """SIGINT makes the CLI stop its server and exit 0; the port is free again."""
    process = cli["process"]
    assert process.poll() is None, "the CLI should still be animating"
    process.send_signal(signal.SIGINT)
    stdout, stderr = process.communicate(timeout=30)
    assert process.returncode == 0, stderr
    assert "stopped" in stdout and "Traceback" not in stderr
    with socket.socket() as s:
        s.bind(("127.0.0.1", cli["port"]))  # would raise if the server still held it


def test_port_in_use_is_one_line_and_writes_nothing(tmp_path):
    """A --port that is taken gives exit 2, one line naming the option and the port, and no output files."""
    with socket.socket() as blocker:
        blocker.bind(("127.0.0.1", 0))
        blocker.listen()
        port = blocker.getsockname()[1]
        env = dict(os.environ, PYTHONPATH=str(REPO))
        result = subprocess.run(
            [sys.executable, "-m", "rrc_rrs_pin.run", "--quiet", "--out", str(tmp_path / "out"), "--port", str(port)],
            capture_output=True, text=True, timeout=300, env=env, cwd=REPO,
        )  # fmt: skip
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and f"--port {port} is already in use" in lines[0]
    assert "port=None" not in lines[0]  # worded for the command line, not for the API
    assert not (tmp_path / "out").exists()
