"""Drive headless Chromium (selenium) against a meshcat page, for tests.

Reusable pieces, e.g. for a CLI test::

    require_chromium()                                # skip, or fail under CI
    with chromium_driver(tmp_path) as driver:
        open_page(driver, viewer.url)                 # or "file:///.../scene.html"
        assert not missing_geometry(driver, viewer.visual_node_names)
        scrub(driver, 0.5)
        position = node_world_position(driver, "/meshcat/rrc_rrs/visuals/platform_0")
        save_screenshot(driver, tmp_path / "shot.png")
        assert screenshot_is_not_blank(tmp_path / "shot.png")

Facts these rely on (meshcat 0.3.2 page, Chromium from Debian):

* the page defines a global ``viewer``; three.js is ``MeshCat.THREE``;
* nodes live under ``viewer.scene_tree`` (``.children[name]``; a geometry
  sits in the node's ``"<object>"`` child). ``scene_tree.find`` creates
  missing nodes, so the lookups here walk ``children`` instead;
* the three.js scene is Y-up: three.js (x, y, z) is world (x, -z, y);
* scrubbing needs ``viewer.animator.play(); viewer.animator.pause();``
  before ``seek(t)``, or the actions are not running and seek does nothing;
* a page can show node names before their geometry: wait for the viewer's
  ready marker (:data:`rrc_rrs_pin.viz.READY_NODE`), then for the geometry;
* WebGL renders in software with ``--use-angle=swiftshader
  --enable-unsafe-swiftshader``; ``--use-gl=swiftshader`` gives a blank page.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import time
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from rrc_rrs_pin.viz import READY_NODE

CHROMIUM = Path("/usr/bin/chromium")
CHROMEDRIVER = Path("/usr/bin/chromedriver")
INSTALL_SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "install_chromium.sh"

CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    # No network here: resolve nothing but the local server, quietly.
    "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1",
)

DEFAULT_TIMEOUT = 30.0
"""Default wait for a page to show a node [s]: software WebGL on a small CI box is slow."""

# three.js world (Y-up) to meshcat/Pinocchio world (Z-up): p_world = THREE_TO_WORLD @ p_three.
THREE_TO_WORLD = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])

# Walks viewer.scene_tree without creating nodes (scene_tree.find creates them).
_FIND_NODE_JS = """
function rrcFindNode(name) {
    let node = viewer.scene_tree;
    for (const part of name.split('/').filter(s => s.length > 0)) {
        node = node.children[part];
        if (node === undefined) { return null; }
    }
    return node;
}
function rrcHasGeometry(node) {
    const child = node.children['<object>'];
    if (child === undefined) { return false; }
    let found = false;
    child.object.traverse(o => { if (o.isMesh || o.isLine || o.isPoints) { found = true; } });
    return found;
}
"""


def in_ci() -> bool:
    """Whether the CI environment variable asks for a strict run (CI=true, 1 or yes)."""
    return os.environ.get("CI", "").strip().lower() in ("1", "true", "yes")


def missing_browser_files() -> list[str]:
    """Return the Chromium executables that are not installed."""
    return [str(p) for p in (CHROMIUM, CHROMEDRIVER) if not (p.is_file() and os.access(p, os.X_OK))]


def require_chromium() -> None:
    """Skip the calling test when Chromium is missing; under CI, fail instead.

    Under CI the browser tests must run, never skip: CI installs Chromium with
    ``scripts/install_chromium.sh`` first.
    """
    missing = missing_browser_files()
    if not missing:
        return
    message = f"headless Chromium is missing ({', '.join(missing)}); install it with `sudo {INSTALL_SCRIPT}`"
    if in_ci():
        pytest.fail(f"CI=true but {message}", pytrace=False)
    pytest.skip(message)


@contextlib.contextmanager
def chromium_driver(tmp_path: Path, width: int = 1024, height: int = 768) -> Iterator:
    """Start headless Chromium with a fresh profile in ``tmp_path``; quit it on exit.

    Args:
        tmp_path: a scratch folder; the profile goes in a new subfolder.
        width: window width [px].
        height: window height [px] (the page gets a bit less).

    Yields:
        A selenium Chrome WebDriver.
    """
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    require_chromium()
    profile = Path(tmp_path) / f"chromium-profile-{time.monotonic_ns()}"
    profile.mkdir(parents=True)
    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)
    for flag in CHROMIUM_FLAGS:
        options.add_argument(flag)
    options.add_argument(f"--window-size={width},{height}")
    options.add_argument(f"--user-data-dir={profile}")
    driver = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=options)
    try:
        driver.set_script_timeout(DEFAULT_TIMEOUT)
        yield driver
    finally:
        driver.quit()
        shutil.rmtree(profile, ignore_errors=True)


def _run(driver, body: str, *args):
    return driver.execute_script(_FIND_NODE_JS + body, *args)


def _wait(predicate, timeout: float, what: str, detail=lambda: ""):
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise TimeoutError(f"{what} within {timeout:g} s{detail()}")
        time.sleep(0.05)


def wait_for_page(driver, timeout: float = DEFAULT_TIMEOUT) -> None:
    """Wait until the page has defined its global meshcat ``viewer``."""
    _wait(
        lambda: driver.execute_script("return typeof viewer !== 'undefined' && viewer.scene_tree !== undefined"),
        timeout,
        f"the page {driver.current_url} did not define the meshcat viewer",
    )


def wait_for_node(driver, name: str, timeout: float = DEFAULT_TIMEOUT) -> None:
    """Wait until the page's scene tree holds the node ``name``, such as "/meshcat/rrc_rrs".

    Raises:
        TimeoutError: naming the node and the top-level nodes present.
    """
    wait_for_page(driver, timeout)
    _wait(
        lambda: _run(driver, "return rrcFindNode(arguments[0]) !== null;", name),
        timeout,
        f"the page never showed node {name}",
        lambda: f"; top-level nodes: {driver.execute_script('return Object.keys(viewer.scene_tree.children)')}",
    )


def open_page(driver, url: str, ready_node: str = READY_NODE, timeout: float = DEFAULT_TIMEOUT) -> None:
    """Load ``url`` (http:// or file://) and wait for the viewer's ready marker."""
    driver.get(url)
    wait_for_node(driver, ready_node, timeout)


def missing_geometry(driver, names: Sequence[str]) -> list[str]:
    """Return the names among ``names`` that the page lacks or shows without geometry."""
    return _run(
        driver,
        "return arguments[0].filter(n => {"
        " const node = rrcFindNode(n); return node === null || !rrcHasGeometry(node); });",
        list(names),
    )


def wait_for_geometry(driver, names: Sequence[str], timeout: float = DEFAULT_TIMEOUT) -> None:
    """Wait until every node in ``names`` shows a mesh, line or points object.

    Raises:
        TimeoutError: listing the nodes still missing.
    """
    names = list(names)
    _wait(
        lambda: not missing_geometry(driver, names),
        timeout,
        "the page did not show every node's geometry",
        lambda: f"; missing: {missing_geometry(driver, names)}",
    )


def node_world_pose(driver, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Return a node's world (position [m] (3,), rotation (3, 3)) in the Z-up world frame.

    Reads ``object.getWorldPosition``/``getWorldQuaternion`` and converts from
    the page's Y-up frame: p_world = THREE_TO_WORLD p_three, R_world =
    THREE_TO_WORLD R_three.

    Raises:
        KeyError: the page has no such node.
    """
    result = _run(
        driver,
        """
        const node = rrcFindNode(arguments[0]);
        if (node === null) { return null; }
        const T = MeshCat.THREE;
        node.object.updateWorldMatrix(true, false);
        const p = node.object.getWorldPosition(new T.Vector3());
        const q = node.object.getWorldQuaternion(new T.Quaternion());
        return [p.x, p.y, p.z, q.x, q.y, q.z, q.w];
        """,
        name,
    )
    if result is None:
        raise KeyError(f"the page has no node {name}")
    p = np.array(result[:3])
    x, y, z, w = result[3:]
    r_three = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    return THREE_TO_WORLD @ p, THREE_TO_WORLD @ r_three


def node_world_position(driver, name: str) -> np.ndarray:
    """Return a node's world position [m] (3,) in the Z-up world frame."""
    return node_world_pose(driver, name)[0]


def animation_duration(driver) -> float:
    """Return the duration of the page's loaded animation [s] (0 when none)."""
    return float(driver.execute_script("return viewer.animator.duration;"))


def wait_for_animation(driver, timeout: float = DEFAULT_TIMEOUT) -> float:
    """Wait until the page has an animation loaded; return its duration [s]."""
    return _wait(lambda: animation_duration(driver), timeout, "the page never loaded an animation")


def scrub(driver, t: float) -> float:
    """Pause the page's animation at time ``t`` [s]; return the time reached.

    ``play(); pause();`` first, so that every action is running; otherwise a
    finished or never-started action ignores ``seek``.
    """
    return float(
        driver.execute_script(
            """
            const a = viewer.animator;
            a.play(); a.pause(); a.seek(arguments[0]);
            return a.actions.reduce((acc, x) => Math.max(acc, x.time), 0);
            """,
            float(t),
        )
    )


def pause_animation(driver) -> None:
    """Stop the page's animation mixer, so that live ``display`` updates stay visible."""
    driver.execute_script("viewer.animator.pause();")


def set_node_visible(driver, name: str, visible: bool) -> None:
    """Show or hide a node (and its subtree) in the page."""
    found = _run(
        driver,
        """
        const node = rrcFindNode(arguments[0]);
        if (node === null) { return false; }
        node.object.visible = arguments[1]; viewer.set_dirty(); return true;
        """,
        name,
        bool(visible),
    )
    if not found:
        raise KeyError(f"the page has no node {name}")


def project_to_ndc(driver, points_world: np.ndarray) -> np.ndarray:
    """Project world points [m] (N, 3) with the page's camera; return (N, 3) NDC, in [-1, 1] on screen."""
    pts = np.atleast_2d(np.asarray(points_world, dtype=float))
    three = (np.linalg.inv(THREE_TO_WORLD) @ pts.T).T
    ndc = driver.execute_script(
        """
        const T = MeshCat.THREE; const cam = viewer.camera;
        cam.updateMatrixWorld(); cam.updateProjectionMatrix();
        return arguments[0].map(p => new T.Vector3(p[0], p[1], p[2]).project(cam).toArray());
        """,
        three.tolist(),
    )
    return np.array(ndc)


def wait_frames(driver, n: int = 3) -> None:
    """Let the page render ``n`` animation frames (before a screenshot)."""
    driver.execute_async_script(
        """
        const done = arguments[arguments.length - 1]; let left = arguments[0];
        viewer.set_dirty();
        function step() { if (--left <= 0) { done(); } else { requestAnimationFrame(step); } }
        requestAnimationFrame(step);
        """,
        int(n),
    )


def save_screenshot(driver, path: Path) -> Path:
    """Render a few frames, then save the page as a PNG at ``path``."""
    wait_frames(driver)
    path = Path(path)
    if not driver.save_screenshot(str(path)):
        raise RuntimeError(f"Chromium could not write the screenshot {path}")
    return path


def non_background_fraction(path: Path, tolerance: int = 12) -> float:
    """Fraction of pixels that differ from their row's background colour.

    meshcat's background is a vertical gradient, constant along each row, so a
    pixel whose colour is more than ``tolerance`` (0-255, any channel) from its
    row's median colour belongs to something drawn: the model, the grid, the
    axes or the controls bar. A failed WebGL canvas or an empty page scores 0.
    """
    rgb = np.asarray(Image.open(path).convert("RGB"), dtype=np.int16)
    row_median = np.median(rgb, axis=1, keepdims=True)
    return float(np.mean(np.any(np.abs(rgb - row_median) > tolerance, axis=2)))


def changed_fraction(path_a: Path, path_b: Path, tolerance: int = 12) -> float:
    """Fraction of pixels whose colour differs by more than ``tolerance`` between two same-size PNGs."""
    a = np.asarray(Image.open(path_a).convert("RGB"), dtype=np.int16)
    b = np.asarray(Image.open(path_b).convert("RGB"), dtype=np.int16)
    if a.shape != b.shape:
        raise ValueError(f"screenshots differ in size: {a.shape} vs {b.shape}")
    return float(np.mean(np.any(np.abs(a - b) > tolerance, axis=2)))


def distinct_colours(path: Path) -> int:
    """Number of distinct RGB colours in a PNG."""
    rgb = np.asarray(Image.open(path).convert("RGB")).reshape(-1, 3)
    return int(np.unique(rgb, axis=0).shape[0])


def screenshot_is_not_blank(path: Path, min_fraction: float = 0.03, min_colours: int = 64) -> bool:
    """Whether a screenshot shows a rendered scene rather than a blank or background-only page.

    Args:
        path: the PNG.
        min_fraction: least fraction of non-background pixels (see
            :func:`non_background_fraction`); meshcat's grid, axes and controls
            bar alone cover about 1 % of a 1024 x 625 page.
        min_colours: least number of distinct colours (shading gives hundreds).
    """
    return non_background_fraction(path) >= min_fraction and distinct_colours(path) >= min_colours
