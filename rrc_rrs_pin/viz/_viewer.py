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
* ``meshcat.Visualizer.close()`` raises: :meth:`MechanismViewer.close` stops
  the server process.
* meshcat's own server launcher cannot take an HTTP port, listens on every
  interface, and its client prints to stdout and leaks a zmq socket: the
  viewer runs its own server process (:mod:`rrc_rrs_pin.viz._server`, bound
  to 127.0.0.1 unless asked otherwise, and dying with its parent) and sets
  the client window up directly. The camera maths lives in
  :mod:`rrc_rrs_pin.viz._camera`.
* ``SetProperty`` lowercases property names, so camelCase three.js fields
  (``filmOffset``) cannot be set from Python.
"""

from __future__ import annotations

import contextlib
import logging
import os
import subprocess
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

from ..errors import ParameterError, ViewerError, unknown_name_message
from ..outputs import atomic_write, ensure_directory
from . import _camera
from ._server import start_server, stop_server

__all__ = [
    "DEFAULT_ROOT_NODE",
    "READY_NODE",
    "MechanismViewer",
    "PlaybackResult",
    "frame_due",
]

logger = logging.getLogger(__name__)

DEFAULT_ROOT_NODE = "rrc_rrs"
"""Default name of the model's node under ``/meshcat``."""

READY_NODE = "/rrc_rrs_pin_ready"
"""Path of the empty marker node that is always the last node of the scene."""

SERVER_REPLY_TIMEOUT = 30.0
"""How long to wait for the meshcat server to acknowledge one command [s]."""

DEFAULT_PATH_COLOR = (1.0, 0.55, 0.0)
"""Default RGB colour of :meth:`MechanismViewer.draw_path` lines, in [0, 1]."""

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
        host: str = "127.0.0.1",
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
                None picks the first free loopback port from 6000 upwards.
            host: the IP address the page listens on. The default,
                127.0.0.1, keeps it to this machine; "0.0.0.0" exposes it to
                the network, deliberately. The zmq commands stay on loopback
                (unless ``zmq_url`` says otherwise).
            q: initial configuration (nq,); default ``pin.neutral(model)``.

        Raises:
            ParameterError: a bad root node name, port, zmq URL, host or q.
            ViewerError: the requested port is in use, or the server did not
                start.
        """
        if not root_node_name or "/" in root_node_name:
            raise ParameterError(f"root_node_name {root_node_name!r} must be a non-empty name without '/'")
        self.model = model
        self.visual_model = visual_model
        self.root_node_name = root_node_name
        self._closed = False
        self._server = start_server(port, zmq_url, host)
        self._proc, self._zmq_url, self._url = self._server.process, self._server.zmq_url, self._server.web_url
        self._finalizer = weakref.finalize(self, stop_server, self._server)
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
            eye = _camera.fitted_eye(tgt, corners, radius)
        else:
            eye = _checked_vector3(position, "camera position")
        if np.linalg.norm(eye) < 1e-6:
            raise ParameterError(
                f"camera position {eye.tolist()} is at the world origin, where the page's camera always aims"
            )
        if np.linalg.norm(eye - tgt) < 1e-6:
            raise ParameterError(f"camera position {eye.tolist()} coincides with its target {tgt.tolist()}")
        try:
            view = _camera.lens_shift(tgt, eye)
        except ValueError:
            raise ParameterError(
                f"camera target {tgt.tolist()} is behind a camera at {eye.tolist()} aiming at the world origin"
            ) from None
        camera = "/Cameras/default/rotated/<object>"
        with self._talking():
            self._viewer["/Cameras/default"].set_transform(np.eye(4))
            self._viewer[camera].set_property("position", (_camera.WORLD_TO_THREE @ eye).tolist())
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
                    i = len(qs) - 1  # past the end: a late caller still ends on the last frame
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
        center, radius = _camera.bounding_sphere(corners)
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
