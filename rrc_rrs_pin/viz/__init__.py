"""Meshcat visualisation of any Pinocchio model: the viewer, its server process and its camera maths.

- :mod:`._viewer`: :class:`MechanismViewer`, live display, playback, recorded
  animation and static HTML;
- :mod:`._server`: the meshcat server process, bound to 127.0.0.1 by default
  and tied to its parent's life;
- :mod:`._camera`: the default view and the lens shift, pure numpy;
- :mod:`._shapes`: spheres and capsules for a model without visuals.
"""

from ..errors import ViewerError
from ._shapes import skeleton_visuals
from ._viewer import DEFAULT_ROOT_NODE, READY_NODE, MechanismViewer, PlaybackResult, frame_due

__all__ = ["DEFAULT_ROOT_NODE", "READY_NODE", "MechanismViewer", "PlaybackResult", "ViewerError", "frame_due", "skeleton_visuals"]
