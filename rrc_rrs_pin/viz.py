"""Meshcat viewer for any Pinocchio model: live display, recorded animation, static HTML.

:class:`MechanismViewer` starts its own meshcat server, loads a model's visual
geometries under one root node, and offers live display and playback, a path
line, a default camera, a recorded animation that the browser's Animations
panel can scrub, and a self-contained HTML export.

Nothing here knows the 2-RRC/1-RRS mechanism: the viewer works from
``(model, visual_model)`` alone, as built by ``pin.buildModelsFromUrdf``.

Page layout (meshcat 0.3.2). Node names are slash paths:

* ``/meshcat/<root>/visuals/<geometry name>``: one node per visual geometry,
  holding its world placement ``oMg`` [m] (see :meth:`MechanismViewer.visual_node_name`);
* ``/meshcat/<root>/paths/<name>``: the lines of :meth:`MechanismViewer.draw_path`;
* :data:`READY_NODE`: an empty marker, always the last node of the scene.

Readiness. A browser that joins late receives the scene node by node, and it
can see node names before their geometry. The viewer therefore keeps one empty
marker node, :data:`READY_NODE`, as the very last node of the scene: it
deletes and re-adds it after every call that builds the scene (construction,
:meth:`~MechanismViewer.draw_path`, :meth:`~MechanismViewer.set_camera`,
:meth:`~MechanismViewer.record_animation`). A page that shows the marker has
received everything sent before it. Test code waits for it.

Coordinates. Meshcat's world is Z-up, like Pinocchio's. Its three.js scene is
rotated so that a world point (x, y, z) [m] has three.js world coordinates
(x, z, -y); conversely three.js (x, y, z) is world (x, -z, y).

Quirks of pin 4.1 with meshcat 0.3.2 that this module works around:

* ``setCameraTarget``/``setCameraPosition``/``setCameraPreset`` raise and
  ``setCameraZoom`` does nothing: :meth:`MechanismViewer.set_camera` writes
  the ``/Cameras/default`` transform and the camera's position directly.
  The page's orbit controls always aim at the world origin, however
  ``/Cameras/default`` is moved, so the target is centred by a lens shift.
* ``meshcat.Visualizer.close()`` raises: :meth:`MechanismViewer.close` kills
  the server process.
* meshcat's own server launcher cannot take an HTTP port, and its client
  prints to stdout and leaks a zmq socket: the viewer launches
  ``meshcat.servers.zmqserver.ZMQWebSocketBridge`` itself and sets the client
  window up directly.
* ``SetProperty`` lowercases property names, so camelCase three.js fields
  (``filmOffset``) cannot be set from Python.
"""

from __future__ import annotations

import contextlib
import errno
import logging
import os
import select
import socket
import subprocess
import sys
import tempfile
import threading
import time
import warnings
import weakref
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlparse

import numpy as np
import pinocchio as pin
import zmq

with warnings.catch_warnings():
    # meshcat 0.3.2 imports zmq.eventloop.ioloop, deprecated since pyzmq 17;
    # harmless here, and it would break `filterwarnings = error` runs.
    warnings.filterwarnings("ignore", message="zmq.eventloop.ioloop is deprecated", category=DeprecationWarning)
    import meshcat
    import meshcat.animation
    import meshcat.geometry as mg
    import meshcat.visualizer
    from pinocchio.visualize import MeshcatVisualizer

from rrc_rrs_pin.errors import ParameterError, RrcRrsError, unknown_name_message
from rrc_rrs_pin.outputs import atomic_write, ensure_directory

__all__ = [
    "DEFAULT_ROOT_NODE",
    "READY_NODE",
    "MechanismViewer",
    "PlaybackResult",
    "ViewerError",
    "frame_due",
]

logger = logging.getLogger(__name__)

DEFAULT_ROOT_NODE = "rrc_rrs"
"""Default name of the model's node under ``/meshcat``."""

READY_NODE = "/rrc_rrs_pin_ready"
"""Path of the empty marker node that is always the last node of the scene."""

SERVER_START_TIMEOUT = 20.0
"""How long to wait for the meshcat server to announce its URLs [s]."""

SERVER_REPLY_TIMEOUT = 30.0
"""How long to wait for the meshcat server to acknowledge one command [s]."""

DEFAULT_PATH_COLOR = (1.0, 0.55, 0.0)
"""Default RGB colour of :meth:`MechanismViewer.draw_path` lines, in [0, 1]."""

# A view from the front (-y), a little to the right and above: the
# mechanism's motion plane is x-z, so this shows it nearly face-on while the
# depth of the legs stays readable.
_DEFAULT_VIEW_DIRECTION = np.array([0.55, -1.0, 0.45])
# Vertical field of view of meshcat 0.3.2's default perspective camera [deg].
_CAMERA_FOV_DEG = 75.0
# Page width/height assumed by the lens shift and the default fit (a
# landscape browser window); other aspects shift the target sideways a bit.
_DESIGN_ASPECT = 16.0 / 10.0
# The default view fills at most this fraction of the page's half-width and
# half-height with the visuals' bounding box.
_CAMERA_FILL = 0.8
# Floor on the fitted bounding-sphere radius, for a model with tiny visuals [m].
_MIN_VIEW_RADIUS = 0.05

# Launched with `python -c`: meshcat's own launcher takes no HTTP port. It
# announces the two URLs on stdout like meshcat does, then points stdout at
# stderr so that later chatter cannot fill a pipe nobody reads.
_SERVER_LAUNCHER = r"""
import os, sys
from meshcat.servers.zmqserver import ZMQWebSocketBridge
zmq_url = sys.argv[1] or None
port = int(sys.argv[2]) if sys.argv[2] else None
bridge = ZMQWebSocketBridge(zmq_url=zmq_url, port=port)
print("zmq_url=" + bridge.zmq_url, flush=True)
print("web_url=" + bridge.web_url, flush=True)
os.dup2(2, 1)
try:
    bridge.run()
except KeyboardInterrupt:
    pass
"""

# meshcat's three.js scene is Y-up: p_three = _WORLD_TO_THREE @ p_world.
_WORLD_TO_THREE = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


class ViewerError(RrcRrsError, RuntimeError):
    """The meshcat server could not start, answer, or bind the requested port."""


@dataclass(frozen=True)
class PlaybackResult:
    """What :meth:`MechanismViewer.play` did.

    Attributes:
        frames_shown: number of configurations sent to the viewer.
        interrupted: True when a stop event or KeyboardInterrupt ended playback
            before the end of the trajectory (always True for ``loop=True``).
        wall_time: wall-clock duration of the playback [s].
    """

    frames_shown: int
    interrupted: bool
    wall_time: float


def frame_due(elapsed: float, dt: float, n_frames: int, speed: float = 1.0, loop: bool = False) -> int | None:
    """Return the index of the frame to show after ``elapsed`` seconds of playback.

    Frame i is due at wall time i * dt / speed. Without looping, playback ends
    once the last frame is due (duration (n_frames - 1) * dt / speed, as in the
    recorded animation); with looping, each frame is held dt / speed and the
    cycle restarts after n_frames * dt / speed. A late caller skips to the
    frame due now instead of drifting.

    Args:
        elapsed: wall time since playback started [s].
        dt: trajectory time step [s].
        n_frames: number of frames.
        speed: playback speed factor (2.0 plays twice as fast).
        loop: whether playback wraps around.

    Returns:
        The frame index, or None once a non-looping playback has passed its
        last frame.
    """
    period = dt / speed
    i = int(elapsed // period) if elapsed > 0.0 else 0
    if loop:
        return i % n_frames
    if i > n_frames - 1:
        return None
    return i


class MechanismViewer:
    """A meshcat viewer of one Pinocchio model, with its own meshcat server.

    Example:
        >>> model, _, visual_model = pin.buildModelsFromUrdf("urdf/rrc_rrs.urdf")
        >>> with MechanismViewer(model, visual_model) as viewer:  # doctest: +SKIP
        ...     viewer.record_animation(qs, dt=0.01)
        ...     viewer.static_html("out/animation.html")

    The server runs in a subprocess until :meth:`close` (or the end of a
    ``with`` block, or interpreter exit). See the module docstring for the
    node names and the readiness marker. One zmq request socket carries every
    command, so use a viewer from one thread at a time (e.g. :meth:`play` in a
    worker thread, stopped through its ``stop_event``).

    Attributes:
        model: the kinematic model.
        visual_model: the visual geometries.
        root_node_name: the model's node under ``/meshcat``.
    """

    def __init__(
        self,
        model: pin.Model,
        visual_model: pin.GeometryModel,
        *,
        collision_model: pin.GeometryModel | None = None,
        root_node_name: str = DEFAULT_ROOT_NODE,
        port: int | None = None,
        zmq_url: str | None = None,
        q: np.ndarray | None = None,
    ):
        """Start a meshcat server, load the model and show it at ``q``.

        Args:
            model: the kinematic model.
            visual_model: its visual geometries.
            collision_model: optional collision geometries, loaded hidden.
            root_node_name: the model's node name under ``/meshcat``; no slash.
            port: HTTP port for the page; None picks the first free port from
                7000 upwards.
            zmq_url: zmq URL the server binds, such as "tcp://127.0.0.1:6001";
                None picks the first free port from 6000 upwards.
            q: initial configuration (nq,); default ``pin.neutral(model)``.

        Raises:
            ParameterError: a bad root node name, port, zmq URL or q.
            ViewerError: the requested port is in use, or the server did not
                start.
        """
        if not root_node_name or "/" in root_node_name:
            raise ParameterError(f"root_node_name {root_node_name!r} must be a non-empty name without '/'")
        self.model = model
        self.visual_model = visual_model
        self.root_node_name = root_node_name
        self._closed = False
        self._proc, self._server_log, self._zmq_url, self._url = _start_server(port, zmq_url)
        self._finalizer = weakref.finalize(self, _stop_server, self._proc, self._server_log)
        try:
            self._viewer = meshcat.Visualizer(window=_connect_window(self._proc, self._zmq_url, self._url))
            self._set_reply_timeout()
            self._viz = MeshcatVisualizer(model, collision_model, visual_model)
            with self._talking():
                self._viz.initViewer(viewer=self._viewer)
                self._viz.loadViewerModel(rootNodeName=root_node_name)
            self._q = pin.neutral(model) if q is None else self._checked_q(q)
            self.display(self._q)
            self.set_camera()
        except BaseException:
            self.close()
            raise
        logger.info("meshcat viewer of %d visual geometries at %s", len(self.visual_node_names), self._url)

    # ------------------------------------------------------------------ names

    @property
    def url(self) -> str:
        """The page's URL, such as "http://127.0.0.1:7000/static/"."""
        return self._url

    @property
    def zmq_url(self) -> str:
        """The zmq URL the server listens on."""
        return self._zmq_url

    @property
    def port(self) -> int:
        """The page's HTTP port."""
        return int(urlparse(self._url).port)

    @property
    def ready_node(self) -> str:
        """Path of the readiness marker node, :data:`READY_NODE`."""
        return READY_NODE

    @property
    def visual_node_names(self) -> tuple[str, ...]:
        """Full page paths of every visual geometry node, in model order."""
        return tuple(self.visual_node_name(g.name) for g in self.visual_model.geometryObjects)

    def visual_node_name(self, geometry_name: str) -> str:
        """Return the page path of a visual geometry: ``/meshcat/<root>/visuals/<name>``.

        Raises:
            ParameterError: no visual geometry has that name.
        """
        names = [g.name for g in self.visual_model.geometryObjects]
        if geometry_name not in names:
            raise ParameterError(unknown_name_message("visual geometry", geometry_name, names))
        return f"/meshcat/{self.root_node_name}/visuals/{geometry_name}"

    # ---------------------------------------------------------------- display

    def display(self, q: np.ndarray) -> None:
        """Show the model at configuration ``q`` (nq,) in every connected page.

        Raises:
            ParameterError: q has the wrong shape or is not finite.
            ViewerError: the server is gone or did not answer.
        """
        q = self._checked_q(q)
        with self._talking():
            self._viz.display(q)
        self._q = q

    def draw_path(
        self,
        points: np.ndarray,
        color: Sequence[float] | int = DEFAULT_PATH_COLOR,
        *,
        name: str = "platform_path",
        linewidth: float = 2.0,
    ) -> str:
        """Draw a polyline through world points, such as the platform's path.

        Drawing again with the same name replaces the line.

        Args:
            points: (N, 3) world points [m], N >= 2.
            color: RGB in [0, 1], or a 0xRRGGBB integer.
            name: the line's node name under ``/meshcat/<root>/paths``.
            linewidth: line width [px]; most WebGL implementations draw 1 px.

        Returns:
            The line's page path.

        Raises:
            ParameterError: bad points, colour or name.
        """
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] < 2:
            raise ParameterError(f"path points have shape {pts.shape}; expected (N, 3) with N >= 2")
        if not np.all(np.isfinite(pts)):
            raise ParameterError(f"path points contain {int(np.sum(~np.isfinite(pts)))} non-finite values")
        if not name or "/" in name:
            raise ParameterError(f"path name {name!r} must be a non-empty name without '/'")
        node = f"/meshcat/{self.root_node_name}/paths/{name}"
        geometry = mg.PointsGeometry(pts.T.astype(np.float32))
        material = mg.LineBasicMaterial(color=_color_to_int(color), linewidth=float(linewidth))
        with self._talking():
            self._viewer[node].set_object(mg.Line(geometry, material))
            self._mark_ready()
        return node

    def set_camera(
        self,
        target: Sequence[float] | None = None,
        position: Sequence[float] | None = None,
    ) -> None:
        """Place the default camera at ``position`` with ``target`` in the image centre.

        With no arguments the view fits the bounding box of the visual
        geometries at the displayed configuration into most of a 16:10 page,
        seen from the front (-y), a little to the right and above.

        How (meshcat 0.3.2 quirk): pin 4.1's ``setCameraTarget`` and
        ``setCameraPosition`` raise, so this writes the ``/Cameras/default``
        transform and the position of ``/Cameras/default/rotated/<object>``
        (a Y-up frame: world offset (x, y, z) is (x, z, -y) there). But the
        page's orbit controls always aim the camera at the world origin,
        wherever ``/Cameras/default`` is moved (three.js r132 ``lookAt`` works
        in world space and the controls' target stays at (0, 0, 0)). So the
        camera rig stays at the origin, which keeps mouse orbiting consistent,
        and a lens shift (the camera's ``view`` offsets) moves ``target`` to
        the image centre. The vertical shift is exact; the horizontal one is
        exact for a 16:10 page or a target in the vertical plane through the
        camera and the z axis, and scales with page aspect / 1.6 otherwise.
        (meshcat lowercases property names, so camelCase camera fields such
        as ``filmOffset`` cannot be set.)

        Args:
            target: point shown in the image centre [m]; default, the centre
                of the visuals' bounding box.
            position: camera position [m]; default, along the default view
                direction at the distance that fits the visuals in a 16:10 page.

        Raises:
            ParameterError: target or position is not a finite 3-vector, the
                position is at the world origin or on the target, or the
                target is behind the camera.
        """
        center, radius, corners = self._visual_bounds()
        tgt = center if target is None else _checked_vector3(target, "camera target")
        if position is None:
            eye = _fitted_eye(tgt, corners, radius)
        else:
            eye = _checked_vector3(position, "camera position")
        if np.linalg.norm(eye) < 1e-6:
            raise ParameterError(
                f"camera position {eye.tolist()} is at the world origin, where the page's camera always aims"
            )
        if np.linalg.norm(eye - tgt) < 1e-6:
            raise ParameterError(f"camera position {eye.tolist()} coincides with its target {tgt.tolist()}")
        (tx, ty), depth = _tangent_coords(tgt[None, :], eye)
        if depth[0] <= 0.0:
            raise ParameterError(
                f"camera target {tgt.tolist()} is behind a camera at {eye.tolist()} aiming at the world origin"
            )
        tan_half = np.tan(np.radians(_CAMERA_FOV_DEG) / 2.0)
        view = {
            "enabled": True,
            "fullWidth": 1.0,
            "fullHeight": 1.0,
            "offsetX": float(tx[0] / (2.0 * tan_half * _DESIGN_ASPECT)),
            "offsetY": float(-ty[0] / (2.0 * tan_half)),
            "width": 1.0,
            "height": 1.0,
        }
        camera = "/Cameras/default/rotated/<object>"
        with self._talking():
            self._viewer["/Cameras/default"].set_transform(np.eye(4))
            self._viewer[camera].set_property("position", (_WORLD_TO_THREE @ eye).tolist())
            self._viewer[camera].set_property("view", view)
            self._mark_ready()
        self._camera_target = tgt
        self._camera_position = eye
        logger.debug("camera at %s looking at %s", eye.round(3).tolist(), tgt.round(3).tolist())

    @property
    def camera(self) -> tuple[np.ndarray, np.ndarray]:
        """The last (target, position) set by :meth:`set_camera`, world frame [m]."""
        return self._camera_target.copy(), self._camera_position.copy()

    # -------------------------------------------------------------- animation

    def record_animation(
        self,
        qs: np.ndarray,
        dt: float,
        *,
        play: bool = True,
        repetitions: int = 1,
    ) -> meshcat.animation.Animation:
        """Record a trajectory as a meshcat animation that the page can scrub.

        Frame i sits at time i * dt [s]. Each frame holds every visual node's
        placement ``oMg`` from ``pin.forwardKinematics`` and
        ``pin.updateGeometryPlacements``; the page interpolates linearly
        (positions) and by slerp (orientations) between frames. The animation
        replaces any earlier one and is part of :meth:`static_html`.

        Args:
            qs: (N, nq) configurations, N >= 1.
            dt: time step between frames [s].
            play: whether pages start playing it as soon as they receive it.
            repetitions: how many times a page plays it.

        Returns:
            The animation sent to the server.

        Raises:
            ParameterError: bad qs, dt or repetitions.
            ViewerError: the server is gone or did not answer.
        """
        qs = self._checked_qs(qs)
        dt = _checked_dt(dt)
        if int(repetitions) < 1:
            raise ParameterError(f"repetitions {repetitions} must be at least 1")
        animation = meshcat.animation.Animation(default_framerate=1.0 / dt)
        for i, q in enumerate(qs):
            with animation.at_frame(self._viewer, i) as frame:
                for node, position, quaternion, scale in self._visual_placements(q):
                    track = frame[node]
                    track.set_property("position", "vector3", position)
                    track.set_property("quaternion", "quaternion", quaternion)
                    if scale is not None:
                        track.set_property("scale", "vector3", scale)
        with self._talking():
            self._viewer.set_animation(animation, play=bool(play), repetitions=int(repetitions))
            self._mark_ready()
        logger.info("recorded an animation of %d frames over %.3f s", len(qs), (len(qs) - 1) * dt)
        return animation

    def play(
        self,
        qs: np.ndarray,
        dt: float,
        speed: float = 1.0,
        loop: bool = False,
        stop_event: threading.Event | None = None,
    ) -> PlaybackResult:
        """Play a trajectory live, paced by the wall clock.

        Frame i is shown at i * dt / speed after the start (see
        :func:`frame_due`); when display falls behind, frames are skipped
        rather than the clock stretched. Playback stops at the end of the
        trajectory (never, with ``loop=True``), when ``stop_event`` is set, or
        on KeyboardInterrupt (Ctrl-C), which play catches: it returns normally
        with ``interrupted=True`` and the viewer stays usable.

        Args:
            qs: (N, nq) configurations.
            dt: time step between configurations [s].
            speed: playback speed factor, > 0.
            loop: whether to wrap around until stopped.
            stop_event: set it from another thread to stop playback.

        Returns:
            What was played.

        Raises:
            ParameterError: bad qs, dt or speed.
            ViewerError: the server is gone or did not answer.
        """
        qs = self._checked_qs(qs)
        dt = _checked_dt(dt)
        if not (np.isfinite(speed) and speed > 0.0):
            raise ParameterError(f"playback speed {speed} must be finite and > 0")
        period = dt / speed
        shown = -1
        frames = 0
        interrupted = False
        start = time.monotonic()
        try:
            while True:
                if stop_event is not None and stop_event.is_set():
                    interrupted = True
                    break
                i = frame_due(time.monotonic() - start, dt, len(qs), speed, loop)
                if i is None:
                    break
                if i != shown:
                    self.display(qs[i])
                    frames += 1
                    shown = i
                    if not loop and i == len(qs) - 1:
                        break
                elapsed = time.monotonic() - start
                wait = period - (elapsed % period)
                if stop_event is not None:
                    stop_event.wait(wait)
                else:
                    time.sleep(wait)
        except KeyboardInterrupt:
            interrupted = True
            # Ctrl-C may land between a zmq request and its reply, which
            # leaves the REQ socket unusable: start a fresh one.
            self._reset_socket()
            logger.info("playback interrupted after %d frames", frames)
        return PlaybackResult(frames_shown=frames, interrupted=interrupted, wall_time=time.monotonic() - start)

    # ----------------------------------------------------------------- export

    def static_html(self, path: str | os.PathLike) -> Path:
        """Write the whole scene, animation included, as one self-contained HTML file.

        The file opens from ``file://`` with no server. It is written
        atomically: to a temporary file in the same folder, then renamed over
        ``path``, so a reader never sees a partial file.

        Args:
            path: the HTML file to write; its folder is created if needed.

        Returns:
            The path written.

        Raises:
            ViewerError: the server is gone or did not answer.
        """
        path = Path(path)
        with self._talking():
            html = self._viewer.static_html()
        ensure_directory(path.parent)
        atomic_write(path, lambda handle: handle.write(html))
        logger.info("wrote static HTML %s (%d bytes)", path, len(html))
        return path

    # -------------------------------------------------------------- lifecycle

    def close(self) -> None:
        """Stop the meshcat server. Safe to call more than once."""
        if self._closed:
            return
        self._closed = True
        viewer = getattr(self, "_viewer", None)
        if viewer is not None:
            with contextlib.suppress(Exception):
                viewer.window.zmq_socket.close(linger=0)
        self._finalizer()
        logger.info("meshcat server at %s stopped", self._url)

    def __enter__(self) -> MechanismViewer:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self._closed else self._url
        return f"MechanismViewer({self.root_node_name!r}, {state})"

    # -------------------------------------------------------------- internals

    def _checked_q(self, q) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (self.model.nq,):
            raise ParameterError(f"configuration has shape {q.shape}; the model needs ({self.model.nq},)")
        if not np.all(np.isfinite(q)):
            raise ParameterError(f"configuration {q.tolist()} is not finite")
        return q

    def _checked_qs(self, qs) -> np.ndarray:
        qs = np.asarray(qs, dtype=float)
        if qs.ndim != 2 or qs.shape[1] != self.model.nq or qs.shape[0] < 1:
            raise ParameterError(f"trajectory has shape {qs.shape}; the model needs (N, {self.model.nq}) with N >= 1")
        bad = np.flatnonzero(~np.all(np.isfinite(qs), axis=1))
        if bad.size:
            raise ParameterError(f"trajectory sample {int(bad[0])} is not finite")
        return qs

    def _visual_placements(self, q: np.ndarray):
        """Yield (node relative to /meshcat, position, quaternion xyzw, scale or None) per visual.

        Mirrors pin's ``MeshcatVisualizer.updatePlacements`` (including the
        plane offset), but keeps the mesh scale out of the rotation so that
        the quaternion stays a rotation.
        """
        data, vdata = self._viz.data, self._viz.visual_data
        pin.forwardKinematics(self.model, data, q)
        pin.updateGeometryPlacements(self.model, data, self.visual_model, vdata)
        for gid, geom in enumerate(self.visual_model.geometryObjects):
            M = vdata.oMg[gid]
            translation = M.translation.copy()
            shape = geom.geometry
            if hasattr(shape, "n") and hasattr(shape, "d") and type(shape).__name__ in ("Plane", "Halfspace"):
                translation = translation + M.rotation @ (shape.d * shape.n)
            scale = np.asarray(geom.meshScale, dtype=float).reshape(3)
            yield (
                f"{self.root_node_name}/visuals/{geom.name}",
                translation.tolist(),
                pin.Quaternion(M.rotation).coeffs().tolist(),
                None if np.allclose(scale, 1.0) else scale.tolist(),
            )

    def _visual_bounds(self) -> tuple[np.ndarray, float, np.ndarray]:
        """Centre [m] and radius [m] of the visuals' world bounding box, and its (8 G, 3) corners [m]."""
        data, vdata = self._viz.data, self._viz.visual_data
        pin.forwardKinematics(self.model, data, self._q)
        pin.updateGeometryPlacements(self.model, data, self.visual_model, vdata)
        corners = []
        for gid, geom in enumerate(self.visual_model.geometryObjects):
            M = vdata.oMg[gid]
            try:
                geom.geometry.computeLocalAABB()
                lo = np.asarray(geom.geometry.aabb_local.min_) * np.asarray(geom.meshScale)
                hi = np.asarray(geom.geometry.aabb_local.max_) * np.asarray(geom.meshScale)
            except (AttributeError, RuntimeError, TypeError):
                lo = hi = np.zeros(3)
            if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
                # Planes and half-spaces are unbounded: frame their origin only.
                lo = hi = np.zeros(3)
            for k in range(8):
                local = np.where([k & 1, k & 2, k & 4], hi, lo)
                corners.append(M.act(local))
        if not corners:
            corners = [np.zeros(3)]
        corners = np.array(corners)
        lo, hi = corners.min(axis=0), corners.max(axis=0)
        center = 0.5 * (lo + hi)
        radius = max(0.5 * float(np.linalg.norm(hi - lo)), _MIN_VIEW_RADIUS)
        return center, radius, corners

    def _mark_ready(self) -> None:
        """Move the readiness marker to the end of the scene (see module docstring)."""
        node = self._viewer[READY_NODE]
        node.delete()
        node.set_transform(np.eye(4))

    def _set_reply_timeout(self) -> None:
        sock = self._viewer.window.zmq_socket
        sock.setsockopt(zmq.RCVTIMEO, int(SERVER_REPLY_TIMEOUT * 1000))
        sock.setsockopt(zmq.SNDTIMEO, int(SERVER_REPLY_TIMEOUT * 1000))

    def _reset_socket(self) -> None:
        window = self._viewer.window
        with contextlib.suppress(Exception):
            window.zmq_socket.close(linger=0)
        window.connect_zmq()
        self._set_reply_timeout()

    @contextlib.contextmanager
    def _talking(self):
        """Guard a conversation with the server: check it lives, turn timeouts into ViewerError."""
        if self._closed:
            raise ViewerError(f"the viewer at {self._url} is closed; create a new MechanismViewer")
        code = self._proc.poll()
        if code is not None:
            raise ViewerError(f"the meshcat server (pid {self._proc.pid}) exited with code {code}")
        try:
            yield
        except zmq.error.Again as exc:
            self._reset_socket()
            raise ViewerError(
                f"the meshcat server at {self._zmq_url} did not answer within {SERVER_REPLY_TIMEOUT:g} s"
            ) from exc


# ------------------------------------------------------------------ helpers


def _tangent_coords(points: np.ndarray, eye: np.ndarray) -> tuple[tuple[np.ndarray, np.ndarray], np.ndarray]:
    """Image-plane tangent coordinates of world points for a camera at ``eye`` aiming at the origin.

    Uses three.js's look-at basis with world +z up: z_c = eye/|eye|,
    x_c = z x z_c normalised, y_c = z_c x x_c; the camera looks along -z_c.

    Returns:
        ((x_c . v / depth, y_c . v / depth), depth) for v = p - eye, with depth = -z_c . v [m].
    """
    z_c = eye / np.linalg.norm(eye)
    x_c = np.cross([0.0, 0.0, 1.0], z_c)
    if np.linalg.norm(x_c) < 1e-9:  # looking straight down or up
        x_c = np.array([1.0, 0.0, 0.0])
    x_c /= np.linalg.norm(x_c)
    y_c = np.cross(z_c, x_c)
    v = points - eye
    depth = -(v @ z_c)
    with np.errstate(divide="ignore", invalid="ignore"):
        return ((v @ x_c) / depth, (v @ y_c) / depth), depth


def _fitted_eye(target: np.ndarray, corners: np.ndarray, radius: float) -> np.ndarray:
    """Nearest camera position along the default view direction that frames every corner."""
    direction = _DEFAULT_VIEW_DIRECTION / np.linalg.norm(_DEFAULT_VIEW_DIRECTION)
    tan_v = np.tan(np.radians(_CAMERA_FOV_DEG) / 2.0)
    tan_h = tan_v * _DESIGN_ASPECT
    distance = 0.5 * radius
    for _ in range(200):
        eye = target + distance * direction
        (x, y), depth = _tangent_coords(np.vstack([target, corners]), eye)
        if np.linalg.norm(eye) > 1e-3 and np.all(depth > 0.02):
            # The lens shift moves the target to the centre: measure from it.
            if np.all(np.abs(x[1:] - x[0]) <= _CAMERA_FILL * tan_h) and np.all(
                np.abs(y[1:] - y[0]) <= _CAMERA_FILL * tan_v
            ):
                return eye
        distance *= 1.05
    return eye


def _checked_dt(dt) -> float:
    dt = float(dt)
    if not (np.isfinite(dt) and dt > 0.0):
        raise ParameterError(f"time step dt = {dt} s must be finite and > 0")
    return dt


def _checked_vector3(v, what: str) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ParameterError(f"{what} {np.asarray(v).tolist()} must be a finite 3-vector [m]")
    return v


def _color_to_int(color) -> int:
    if isinstance(color, (int, np.integer)) and not isinstance(color, bool):
        if not 0 <= int(color) <= 0xFFFFFF:
            raise ParameterError(f"colour {color:#x} is outside 0x000000..0xffffff")
        return int(color)
    rgb = np.asarray(color, dtype=float)
    if rgb.shape != (3,) or not np.all((rgb >= 0.0) & (rgb <= 1.0)):
        raise ParameterError(f"colour {rgb.tolist()} must be RGB with components in [0, 1]")
    r, g, b = (int(round(255 * c)) for c in rgb)
    return (r << 16) | (g << 8) | b


def _connect_window(proc: subprocess.Popen, zmq_url: str, web_url: str) -> meshcat.visualizer.ViewerWindow:
    """A meshcat ViewerWindow on our own server.

    ``ViewerWindow(zmq_url, start_server=False)`` would print the URL, ask
    the server for it again and leak its first zmq socket; the URLs are
    already known, so set the window up directly.
    """
    window = meshcat.visualizer.ViewerWindow.__new__(meshcat.visualizer.ViewerWindow)
    window.server_proc = proc
    window.zmq_url = zmq_url
    window.web_url = web_url
    window.connect_zmq()
    return window


def _port_in_use(host: str, port: int) -> bool:
    """Whether binding (host, port) fails with EADDRINUSE, as the server's bind would."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        # Tornado and zmq set SO_REUSEADDR too; without it a socket in
        # TIME_WAIT would look busy here but not to the server.
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                return True
            raise ViewerError(f"cannot bind {host or '*'}:{port}: {exc.strerror}") from exc
    return False


def _zmq_tcp_host_port(zmq_url: str) -> tuple[str, int] | None:
    parsed = urlparse(zmq_url)
    if parsed.scheme != "tcp":
        return None
    if parsed.port is None:
        raise ParameterError(f"zmq_url {zmq_url!r} has no port; expected e.g. 'tcp://127.0.0.1:6001'")
    return parsed.hostname or "127.0.0.1", parsed.port


def _start_server(port: int | None, zmq_url: str | None):
    """Launch the meshcat server; return (process, stderr log file, zmq url, web url)."""
    if port is not None:
        if isinstance(port, bool) or not isinstance(port, (int, np.integer)) or not 1 <= int(port) <= 65535:
            raise ParameterError(f"HTTP port {port!r} must be an integer in 1..65535")
        port = int(port)
        # The page server listens on every interface (tornado's default).
        if _port_in_use("", port):
            raise ViewerError(f"HTTP port {port} is already in use; pass another port, or port=None to pick a free one")
    if zmq_url is not None:
        host_port = _zmq_tcp_host_port(zmq_url)
        if host_port is not None and _port_in_use(*host_port):
            raise ViewerError(f"zmq port {host_port[1]} of {zmq_url} is already in use; pass another zmq_url or None")

    log = tempfile.TemporaryFile()
    proc = subprocess.Popen(
        [sys.executable, "-c", _SERVER_LAUNCHER, zmq_url or "", "" if port is None else str(port)],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=log,
        # Own session: Ctrl-C in the terminal reaches the caller, not the server.
        start_new_session=True,
    )
    announced: dict[str, str] = {}
    buffer = b""
    deadline = time.monotonic() + SERVER_START_TIMEOUT
    try:
        fd = proc.stdout.fileno()
        while len(announced) < 2:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise ViewerError(f"the meshcat server did not start within {SERVER_START_TIMEOUT:g} s")
            ready, _, _ = select.select([fd], [], [], min(remaining, 0.2))
            chunk = os.read(fd, 4096) if ready else b""
            if ready and not chunk:
                proc.wait(timeout=5)
                raise ViewerError(_server_failure_message(proc.returncode, log, port, zmq_url))
            buffer += chunk
            *lines, buffer = buffer.split(b"\n")
            for line in lines:
                key, _, value = line.decode("utf-8", "replace").strip().partition("=")
                if key in ("zmq_url", "web_url"):
                    announced[key] = value
    except BaseException:
        _stop_server(proc, log)
        raise
    proc.stdout.close()
    logger.debug("meshcat server pid %d: zmq %s, web %s", proc.pid, announced["zmq_url"], announced["web_url"])
    return proc, log, announced["zmq_url"], announced["web_url"]


def _server_failure_message(code: int | None, log, port: int | None, zmq_url: str | None) -> str:
    log.seek(0)
    lines = [ln.strip() for ln in log.read().decode("utf-8", "replace").splitlines() if ln.strip()]
    last = lines[-1] if lines else "no output"
    if "Address already in use" in last or "EADDRINUSE" in last:
        if port is not None:
            return f"HTTP port {port} is already in use; pass another port, or port=None to pick a free one"
        return f"zmq address {zmq_url} is already in use; pass another zmq_url or None"
    return f"the meshcat server exited with code {code}: {last}"


def _stop_server(proc: subprocess.Popen, log) -> None:
    """Kill the server process and reap it (meshcat's Visualizer.close() raises)."""
    if proc.poll() is None:
        proc.kill()
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(timeout=5)
    if proc.stdout is not None and not proc.stdout.closed:
        proc.stdout.close()
    with contextlib.suppress(Exception):
        log.close()
