"""Tests of rrc_rrs_pin.viz: a real meshcat server, checked in real headless Chromium.

The browser tests read the page itself (``viewer.scene_tree``, three.js world
poses, screenshots), so they fail when the page does not show the model where
Pinocchio puts it. Without Chromium they skip, except under CI=true, where
they fail (see tests/browser.py and scripts/install_chromium.sh).

Model: urdf/rrc_rrs.urdf loaded with ``pin.buildModelsFromUrdf`` alone (the
viewer is generic; the closures play no part), moved along an arbitrary smooth
tree motion. Its platform link is ``platform``.

Set RRC_RRS_VIZ_SCREENSHOT=/some/file.png to keep the live page's screenshot.
"""

from __future__ import annotations

import _thread
import os
import shutil
import socket
import threading
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from rrc_rrs_pin.errors import ParameterError, ClosedLoopError
from rrc_rrs_pin.viz import READY_NODE, MechanismViewer, ViewerError, frame_due

try:  # tests/ is on sys.path under pytest's default import mode ...
    import browser
except ImportError:  # ... or a package, if tests/__init__.py appears.
    from tests import browser

REPO = Path(__file__).resolve().parents[1]
MECHANISM_URDF = REPO / "urdf" / "rrc_rrs.urdf"
PLATFORM_BODY = "platform"

# Page poses come from float32 keyframes (three.js) and msgpack float32 matrices
# of a < 1 m scene: ~1e-7 m of rounding. 1e-6 m still catches any frame or
# axis mistake, which is centimetres.
POSITION_TOL = 1e-6  # [m]
ROTATION_TOL = 1e-6  # max |R_page - R_fk| entry, same float32 rounding
# The default camera must put its target in the image centre: vertically the
# lens shift is exact; horizontally it assumes a 16:10 page and this one is
# 1024 x 625 (1.64), off by the ratio of aspects.
NDC_CENTRE_TOL = 0.05
# Hiding the model must change at least this fraction of the screenshot: the
# default camera frames the model, so it covers several per cent of the page.
MIN_MODEL_COVERAGE = 0.02

N_FRAMES = 41
DT = 0.05  # [s]
SCRUB_FRAMES = (10, 30)  # keyframe indices checked after scrubbing


def load_models():
    """Return (model, visual_model, name of the body checked) for the mechanism's URDF."""
    model, _, visual_model = pin.buildModelsFromUrdf(str(MECHANISM_URDF))
    return model, visual_model, PLATFORM_BODY


def trajectory(model: pin.Model, n: int = N_FRAMES) -> np.ndarray:
    """A smooth seeded (n, nq) motion from the neutral configuration, valid for any joint types."""
    rng = np.random.default_rng(20240611)
    qa = pin.neutral(model)
    qb = pin.integrate(model, qa, rng.uniform(-0.8, 0.8, model.nv))
    s = 0.5 - 0.5 * np.cos(np.linspace(0.0, np.pi, n))
    return np.array([pin.interpolate(model, qa, qb, si) for si in s])


def fk_geometry_poses(model, visual_model, q) -> dict[str, pin.SE3]:
    """World placement of every visual geometry from forwardKinematics alone: oMi[parent] * placement."""
    data = model.createData()
    pin.forwardKinematics(model, data, q)
    return {g.name: data.oMi[g.parentJoint] * g.placement for g in visual_model.geometryObjects}


def body_geometries(model, visual_model, body: str) -> list[str]:
    names = [g.name for g in visual_model.geometryObjects if model.frames[g.parentFrame].name == body]
    assert names, f"no visual geometry is attached to body {body!r}"
    return names


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def max_pose_errors(driver, viewer, expected: dict[str, pin.SE3]) -> tuple[float, float]:
    """Largest page-vs-FK position error [m] and rotation-entry error over the expected geometries."""
    dp, dr = 0.0, 0.0
    for name in expected:
        p, R = browser.node_world_pose(driver, viewer.visual_node_name(name))
        dp = max(dp, float(np.linalg.norm(p - expected[name].translation)))
        dr = max(dr, float(np.max(np.abs(R - expected[name].rotation))))
    return dp, dr


# ------------------------------------------------------------------ fixtures


@pytest.fixture(scope="module")
def models():
    return load_models()


@pytest.fixture(scope="module")
def qs(models):
    return trajectory(models[0])


@pytest.fixture(scope="module")
def viewer(models, qs):
    """A viewer with the test trajectory recorded and its platform path drawn."""
    model, visual_model, body = models
    with MechanismViewer(model, visual_model) as v:
        v.record_animation(qs, DT)
        first = body_geometries(model, visual_model, body)[0]
        path = np.array([fk_geometry_poses(model, visual_model, q)[first].translation for q in qs])
        v.draw_path(path)
        yield v


@pytest.fixture(scope="module")
def live_page(viewer, tmp_path_factory):
    """Chromium showing the viewer's page, joined after the scene was built."""
    with browser.chromium_driver(tmp_path_factory.mktemp("live")) as driver:
        browser.open_page(driver, viewer.url)
        browser.wait_for_geometry(driver, viewer.visual_node_names)
        yield driver


@pytest.fixture(scope="module")
def static_page(viewer, tmp_path_factory):
    """Chromium showing the static HTML export from file:// (the page never contacts a server)."""
    folder = tmp_path_factory.mktemp("static")
    html = viewer.static_html(folder / "scene.html")
    with browser.chromium_driver(folder) as driver:
        browser.open_page(driver, html.resolve().as_uri())
        browser.wait_for_geometry(driver, viewer.visual_node_names)
        yield driver


# ----------------------------------------------------------- without browser


def test_requested_port_in_use_raises_viewer_error_naming_it(models):
    """A requested HTTP port that another socket holds gives a one-line ViewerError naming the port."""
    model, visual_model, _ = models
    with socket.socket() as blocker:
        blocker.bind(("127.0.0.1", 0))
        blocker.listen()
        port = blocker.getsockname()[1]
        with pytest.raises(ViewerError, match=rf"HTTP port {port} is already in use") as info:
            MechanismViewer(model, visual_model, port=port)
    assert isinstance(info.value, ClosedLoopError)
    assert "\n" not in str(info.value)


def test_requested_zmq_port_in_use_raises_viewer_error_naming_it(models):
    """A requested zmq URL whose port is taken gives a ViewerError naming that port."""
    model, visual_model, _ = models
    with socket.socket() as blocker:
        blocker.bind(("127.0.0.1", 0))
        blocker.listen()
        port = blocker.getsockname()[1]
        with pytest.raises(ViewerError, match=rf"zmq port {port} .* is already in use"):
            MechanismViewer(model, visual_model, zmq_url=f"tcp://127.0.0.1:{port}")


def test_requested_free_port_is_used(models):
    """Asking for a free HTTP port serves the page on exactly that port."""
    model, visual_model, _ = models
    port = free_port()
    with MechanismViewer(model, visual_model, port=port) as v:
        assert v.port == port
        assert v.url == f"http://127.0.0.1:{port}/static/"


def test_close_stops_the_server_and_later_calls_raise(models):
    """After close() the server process is gone and display raises ViewerError; close is idempotent."""
    model, visual_model, _ = models
    v = MechanismViewer(model, visual_model)
    proc = v._proc
    v.close()
    assert proc.poll() is not None
    with pytest.raises(ViewerError, match="closed"):
        v.display(pin.neutral(model))
    v.close()


def test_bad_inputs_raise_parameter_errors(viewer, models):
    """Wrong shapes, non-finite values and bad timing parameters are refused with ParameterError."""
    model = models[0]
    with pytest.raises(ParameterError, match=rf"\({model.nq},\)"):
        viewer.display(np.zeros(model.nq + 1))
    with pytest.raises(ParameterError, match="not finite"):
        viewer.display(np.full(model.nq, np.nan))
    with pytest.raises(ParameterError, match="dt = 0.0 s"):
        viewer.record_animation(np.zeros((3, model.nq)), 0.0)
    with pytest.raises(ParameterError, match=r"\(N, 3\)"):
        viewer.draw_path(np.zeros((5, 2)))
    with pytest.raises(ParameterError, match="speed"):
        viewer.play(np.zeros((3, model.nq)), 0.1, speed=0.0)
    with pytest.raises(ParameterError, match="did you mean"):
        viewer.visual_node_name(viewer.visual_model.geometryObjects[0].name + "x")


def test_frame_due_follows_the_wall_clock():
    """Frame i is due at i*dt/speed; late callers skip ahead; non-looping playback ends after the last frame."""
    assert frame_due(0.0, 0.1, 5) == 0
    assert frame_due(0.25, 0.1, 5) == 2
    assert frame_due(0.25, 0.1, 5, speed=2.0) == 4
    assert frame_due(0.41, 0.1, 5) == 4
    assert frame_due(0.51, 0.1, 5) is None
    assert frame_due(0.51, 0.1, 5, loop=True) == 0
    assert frame_due(0.75, 0.1, 5, loop=True) == 2


def test_play_stops_on_keyboard_interrupt_and_viewer_stays_usable(viewer, qs):
    """Ctrl-C during a looping play() ends it cleanly (interrupted=True) and the viewer still works."""
    timer = threading.Timer(0.3, _thread.interrupt_main)
    fallback = threading.Event()
    guard = threading.Timer(10.0, fallback.set)  # never hang the suite if the interrupt is lost
    timer.start()
    guard.start()
    try:
        result = viewer.play(qs, DT, loop=True, stop_event=fallback)
    finally:
        timer.cancel()
        guard.cancel()
    assert result.interrupted
    assert not fallback.is_set(), "play() ran until the fallback stop event, not the KeyboardInterrupt"
    assert result.frames_shown >= 2
    viewer.display(qs[0])  # the zmq socket survived the interrupt


def test_play_stops_on_stop_event_from_another_thread(viewer, qs):
    """Setting the stop event ends a looping play() running in a worker thread."""
    stop = threading.Event()
    results = []
    worker = threading.Thread(target=lambda: results.append(viewer.play(qs, DT, loop=True, stop_event=stop)))
    worker.start()
    threading.Timer(0.3, stop.set).start()
    worker.join(timeout=10.0)
    assert not worker.is_alive()
    assert results and results[0].interrupted and results[0].frames_shown >= 2


def test_play_without_loop_shows_first_and_last_frame(viewer, qs):
    """A short non-looping play() shows frames in order, ends by itself, and ends on the last frame."""
    shown = []
    original = viewer.display

    def spy(q):
        shown.append(np.array(q))
        original(q)

    viewer.display = spy
    try:
        result = viewer.play(qs[:6], 0.02, speed=2.0)
    finally:
        del viewer.display
    assert not result.interrupted
    assert np.array_equal(shown[0], qs[0]) and np.array_equal(shown[-1], qs[5])
    assert result.frames_shown == len(shown)


def test_static_html_is_written_atomically(viewer, tmp_path, monkeypatch):
    """static_html goes through a temp file in the same folder: a failed rename leaves the old file and no debris."""
    target = tmp_path / "scene.html"
    target.write_text("old")
    seen = []

    def failing_replace(src, dst):
        seen.append((Path(src).parent, Path(dst)))
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", failing_replace)
    with pytest.raises(OSError, match="disk full"):
        viewer.static_html(target)
    monkeypatch.undo()
    assert seen == [(tmp_path, target)]
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene.html"]
    viewer.static_html(target)
    assert target.read_text().lstrip().startswith("<!DOCTYPE html>")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene.html"]


def test_missing_chromium_fails_under_ci_and_skips_otherwise(monkeypatch, tmp_path):
    """Without Chromium the browser tests fail under CI=true (naming the install script) and skip otherwise."""
    monkeypatch.setattr(browser, "CHROMIUM", tmp_path / "no-chromium")
    monkeypatch.setenv("CI", "true")
    with pytest.raises(pytest.fail.Exception, match="install_chromium.sh"):
        browser.require_chromium()
    monkeypatch.delenv("CI")
    with pytest.raises(pytest.skip.Exception, match="no-chromium"):
        browser.require_chromium()


# -------------------------------------------------------------- live browser


def test_live_page_shows_every_visual_node_and_the_ready_marker(live_page, viewer):
    """The served page holds every visual geometry node, with geometry, plus the path line and ready marker."""
    names = list(viewer.visual_node_names)
    assert len(names) == len(viewer.visual_model.geometryObjects) > 0
    assert browser.missing_geometry(live_page, names) == []
    assert browser.missing_geometry(live_page, [f"/meshcat/{viewer.root_node_name}/paths/platform_path"]) == []
    browser.wait_for_node(live_page, READY_NODE, timeout=1.0)
    assert browser.missing_geometry(live_page, [names[0] + "_no_such_node"]) == [names[0] + "_no_such_node"]


def test_live_page_path_line_runs_through_the_platform_path(live_page, viewer, models, qs):
    """The drawn path's vertices in the page are the platform geometry's FK positions along the trajectory."""
    model, visual_model, body = models
    first = body_geometries(model, visual_model, body)[0]
    expected = np.array([fk_geometry_poses(model, visual_model, q)[first].translation for q in qs])
    vertices = np.array(
        live_page.execute_script(
            "const n = viewer.scene_tree.children['meshcat'].children[arguments[0]].children['paths']"
            ".children['platform_path'].children['<object>'].object;"
            "return Array.from(n.geometry.attributes.position.array);",
            viewer.root_node_name,
        )
    ).reshape(-1, 3)
    assert vertices.shape == expected.shape
    assert np.max(np.abs(vertices - expected)) < POSITION_TOL  # float32 vertices


@pytest.mark.parametrize("k", SCRUB_FRAMES)
def test_live_page_scrubbed_animation_matches_forward_kinematics(live_page, viewer, models, qs, k):
    """Scrubbed to t = k dt, every visual node's page pose equals Pinocchio FK at qs[k] (1e-6 m)."""
    model, visual_model, body = models
    assert browser.wait_for_animation(live_page) == pytest.approx((N_FRAMES - 1) * DT)
    assert browser.scrub(live_page, k * DT) == pytest.approx(k * DT)
    expected = fk_geometry_poses(model, visual_model, qs[k])
    dp, dr = max_pose_errors(live_page, viewer, expected)
    assert dp < POSITION_TOL and dr < ROTATION_TOL
    # The check is not vacuous: the platform moved between the two scrub instants.
    other = fk_geometry_poses(model, visual_model, qs[SCRUB_FRAMES[0] + SCRUB_FRAMES[1] - k])
    name = body_geometries(model, visual_model, body)[0]
    assert np.linalg.norm(other[name].translation - expected[name].translation) > 1e-3


def test_live_page_follows_display_while_playing(live_page, viewer, models, qs):
    """While play() runs, every sampled page pose of the platform is FK of some trajectory frame, and it moves."""
    model, visual_model, body = models
    name = body_geometries(model, visual_model, body)[0]
    node = viewer.visual_node_name(name)
    browser.pause_animation(live_page)  # the page's mixer would override live transforms
    fk = np.array([fk_geometry_poses(model, visual_model, q)[name].translation for q in qs])
    stop = threading.Event()
    worker = threading.Thread(target=viewer.play, args=(qs, DT), kwargs={"loop": True, "stop_event": stop})
    worker.start()
    try:
        samples = []
        for _ in range(12):
            samples.append(browser.node_world_position(live_page, node))
            stop.wait(0.08)
    finally:
        stop.set()
        worker.join(timeout=10.0)
    errors = [float(np.min(np.linalg.norm(fk - p, axis=1))) for p in samples]
    assert max(errors) < POSITION_TOL
    assert np.ptp(np.array(samples), axis=0).max() > 1e-3


def test_live_page_camera_centres_target_and_frames_model(live_page, viewer, models, qs):
    """The default camera puts its target at the image centre and every visual origin inside the image."""
    target, _ = viewer.camera
    ndc = browser.project_to_ndc(live_page, target)[0]
    assert abs(ndc[1]) < 1e-6 and abs(ndc[0]) < NDC_CENTRE_TOL
    origins = np.array([browser.node_world_position(live_page, n) for n in viewer.visual_node_names])
    inside = browser.project_to_ndc(live_page, origins)
    assert np.all(np.abs(inside[:, :2]) < 1.0)


def test_live_page_screenshot_shows_the_model(live_page, viewer, tmp_path):
    """The screenshot is not blank, and hiding the model changes a real share of its pixels."""
    browser.scrub(live_page, SCRUB_FRAMES[1] * DT)
    shot = browser.save_screenshot(live_page, tmp_path / "live.png")
    root = f"/meshcat/{viewer.root_node_name}"
    browser.set_node_visible(live_page, root, False)
    try:
        hidden = browser.save_screenshot(live_page, tmp_path / "hidden.png")
    finally:
        browser.set_node_visible(live_page, root, True)
    assert browser.screenshot_is_not_blank(shot)
    assert not browser.screenshot_is_not_blank(hidden), "a model-less page must not count as a rendered scene"
    assert browser.changed_fraction(shot, hidden) > MIN_MODEL_COVERAGE
    if os.environ.get("RRC_RRS_VIZ_SCREENSHOT"):
        shutil.copyfile(shot, os.environ["RRC_RRS_VIZ_SCREENSHOT"])


# ------------------------------------------------------------ static browser


def test_static_page_shows_every_visual_node(static_page, viewer):
    """The file:// export holds every visual geometry node, with geometry, and the ready marker."""
    assert static_page.current_url.startswith("file://")
    assert browser.missing_geometry(static_page, viewer.visual_node_names) == []
    browser.wait_for_node(static_page, READY_NODE, timeout=1.0)


@pytest.mark.parametrize("k", SCRUB_FRAMES)
def test_static_page_scrubbed_animation_matches_forward_kinematics(static_page, viewer, models, qs, k):
    """In the file:// export, scrubbed to t = k dt, every page pose equals Pinocchio FK at qs[k]."""
    model, visual_model, _ = models
    assert browser.wait_for_animation(static_page) == pytest.approx((N_FRAMES - 1) * DT)
    browser.scrub(static_page, k * DT)
    expected = fk_geometry_poses(model, visual_model, qs[k])
    dp, dr = max_pose_errors(static_page, viewer, expected)
    assert dp < POSITION_TOL and dr < ROTATION_TOL


def test_static_page_screenshot_is_not_blank(static_page, tmp_path):
    """The file:// export renders the scene: its screenshot is not blank."""
    browser.scrub(static_page, SCRUB_FRAMES[0] * DT)
    shot = browser.save_screenshot(static_page, tmp_path / "static.png")
    assert browser.screenshot_is_not_blank(shot)


def test_server_host_is_an_ip_address_and_its_url_is_reachable():
    """Hosts must be IP addresses; a wildcard address prints a loopback URL, IPv6 gets brackets."""
    from rrc_rrs_pin.viz import _server

    assert _server.checked_host("127.0.0.1") == "127.0.0.1" and _server.checked_host("::1") == "::1"
    with pytest.raises(ParameterError, match="must be an IP address"):
        _server.checked_host("localhost")
    assert _server._display_host("0.0.0.0") == "127.0.0.1"
    assert _server._display_host("::") == "[::1]" and _server._display_host("::1") == "[::1]"
    assert _server._display_host("192.168.1.5") == "192.168.1.5"


def test_a_bad_host_starts_no_server(models):
    """MechanismViewer(host="example.org") is a ParameterError raised before any process starts."""
    model, visual_model, _ = models
    def children() -> set[str]:
        return set(Path(f"/proc/self/task/{os.getpid()}/children").read_text().split())

    before = children()
    with pytest.raises(ParameterError, match="example.org"):
        MechanismViewer(model, visual_model, host="example.org")
    assert children() <= before
