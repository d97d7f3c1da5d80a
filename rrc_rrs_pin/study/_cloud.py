"""The workspace as a coloured point cloud in the meshcat view, and its static HTML.

Each regular grid pose (x_p, z_p, gamma) of a mode becomes one point at
(x_p, b4 gamma, z_p) in the world: the platform centre's position, with the
rotation gamma drawn along Y as the arc it sweeps at the platform's
half-width b4 (the same homogenisation as the conditioning index). Points are
coloured by the conditioning index (viridis: dark is near a singularity).

The cloud goes into a :class:`rrc_rrs_pin.viz.MechanismViewer`'s scene
through a second meshcat client on the viewer's public ``zmq_url``, so the
viewer's own HTML export (``static_html``) carries it.
"""

from __future__ import annotations

import meshcat
import meshcat.geometry as mg
import numpy as np
from matplotlib import colormaps

from ._workspace import PoseMap

CLOUD_NODE = "/meshcat/workspace"
"""The clouds' parent node; each mode's cloud is ``CLOUD_NODE/<mode name>``."""

POINT_SIZE = 0.006
"""Point size in the page [m]."""


class _ClientWindow(meshcat.visualizer.ViewerWindow):
    """A client of a running meshcat server on one zmq socket.

    meshcat's own ``ViewerWindow(zmq_url, start_server=False)`` opens a second
    socket without closing the first, and prints the page's URL.
    """

    def __init__(self, zmq_url: str):
        self.server_proc, self.zmq_url, self.web_url = None, zmq_url, None
        self.connect_zmq()


def cloud_points(pose_map: PoseMap, b4: float) -> tuple[np.ndarray, np.ndarray]:
    """World positions and RGB colours of a mode's regular poses, each (3, K) float32."""
    p = pose_map.poses[pose_map.regular]
    position = np.stack([p[:, 0], b4 * p[:, 2], p[:, 1]]).astype(np.float32)
    colour = colormaps["viridis"](pose_map.conditioning[pose_map.regular])[:, :3].T.astype(np.float32)
    return position, colour


def task_cloud_points(task_map, coordinates: tuple[str, ...], anchor: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World positions and RGB colours of a template map's regular poses, each (3, K) float32.

    A pose's x, y and z coordinates place its point; a position coordinate the
    task does not control keeps the home frame's (``anchor``, shape (3,) [m]);
    rotation coordinates are not drawn. Colour: kappa (viridis).
    """
    points = task_map.points[task_map.regular]
    position = np.tile(np.asarray(anchor, dtype=float)[:, None], (1, len(points)))
    for k, name in enumerate(coordinates):
        if name in ("x", "y", "z"):
            position["xyz".index(name)] = points[:, k]
    colour = colormaps["viridis"](task_map.conditioning[task_map.regular])[:, :3].T
    return position.astype(np.float32), colour.astype(np.float32)


def add_workspace_clouds(viewer, maps: dict[str, PoseMap], b4: float, *, visible: str | None = None) -> list[str]:
    """Add one cloud per mode under :data:`CLOUD_NODE`; only ``visible`` (default: the first) is shown.

    Args:
        viewer: a MechanismViewer (anything with a meshcat ``zmq_url``).
        maps: {mode name: map of the grid}.
        b4: the platform's half-width [m] that scales gamma.

    Returns:
        The node paths written.
    """
    return add_clouds(viewer, {name: cloud_points(m, b4) for name, m in maps.items()}, visible=visible)


def add_clouds(viewer, clouds: dict[str, tuple[np.ndarray, np.ndarray]], *, visible: str | None = None) -> list[str]:
    """Add the point clouds {name: (positions (3, K), colours (3, K))} under :data:`CLOUD_NODE`; only ``visible`` shows."""
    window = _ClientWindow(viewer.zmq_url)
    client = meshcat.Visualizer(window=window)
    try:
        nodes = []
        visible = visible or next(iter(clouds))
        for name, (position, colour) in clouds.items():
            node = client[CLOUD_NODE.removeprefix("/meshcat/")][name]
            node.set_object(mg.PointCloud(position, colour, size=POINT_SIZE))
            node.set_property("visible", name == visible)
            nodes.append(f"{CLOUD_NODE}/{name}")
        return nodes
    finally:
        window.zmq_socket.close(linger=0)


def publish(viewer, path, *, view: bool, what: str):
    """Write the viewer's scene as one static HTML file; with ``view``, keep the live page open until Ctrl-C."""
    written = viewer.static_html(path)
    if view:
        print(f"meshcat: {viewer.url}  ({what}; Ctrl-C to stop)", flush=True)
        try:
            while True:
                input()
        except (KeyboardInterrupt, EOFError):
            pass
    return written
