"""The one exception family of rrc_rrs_pin.

Every error the library raises on bad input derives from :class:`ClosedLoopError`,
so a front-end can turn any of them into a single line for the user. The
generic members live with the closed-loop layer (``rrc_rrs_pin.closedloop``)
and are re-exported here; the 2-RRC/1-RRS's own errors are defined here.
Attributes are declared on each class and set by its constructor.
"""

from __future__ import annotations

import os
from pathlib import Path

from .closedloop import _errors as _generic
from .closedloop._errors import *  # noqa: F403 -- the generic family, listed in _generic.__all__
from .closedloop._errors import ClosedLoopError, SingularConfigurationError, unknown_name_message


class RrcRrsError(ClosedLoopError):
    """Base class of the errors that belong to the 2-RRC/1-RRS and to the front-ends."""


class UnreachablePoseError(RrcRrsError, ValueError):
    """A platform pose lies outside the reach of one leg.

    Attributes:
        leg: the leg number, 1 to 3.
        pose: the platform pose (x_p, z_p, gamma) [m, m, rad].
        excess: how far the leg's target lies outside its reach [m].
        time: the trajectory time of the pose [s], when known.
        index: the failing sample's index among the poses given, when known.
    """

    leg: int
    pose: tuple[float, float, float]
    excess: float
    time: float | None
    index: int | None

    def __init__(self, message: str, *, leg: int, pose, excess: float, time: float | None = None, index: int | None = None):
        super().__init__(message)
        self.leg = int(leg)
        self.pose = tuple(float(v) for v in pose)
        self.excess = float(excess)
        self.time = None if time is None else float(time)
        self.index = None if index is None else int(index)


class WorkingModeError(RrcRrsError, ValueError):
    """Actuator angles that assemble, but not in the requested working mode.

    Attributes:
        theta: the actuator angles [rad].
        mode: the requested working mode's name.
        reached: the names of the modes these angles do assemble in (may be empty).
    """

    theta: tuple[float, ...]
    mode: str
    reached: tuple[str, ...]

    def __init__(self, message: str, *, theta, mode: str, reached=()):
        super().__init__(message)
        self.theta = tuple(float(v) for v in theta)
        self.mode = str(mode)
        self.reached = tuple(str(r) for r in reached)


class SingularMotionError(SingularConfigurationError):
    """A sampled motion meets a singularity at a sample or crosses one between samples.

    Attributes:
        kind: "inverse" (a leg stretched or folded) or "direct" (det Jx = 0).
        interval: the times (start, end) that bracket the singularity [s];
            start == end when a sample lies on it.
        leg: the leg 1 to 3 of an inverse singularity; None for a direct one.
    """

    kind: str
    interval: tuple[float, float]
    leg: int | None

    def __init__(self, message: str, *, kind: str, interval: tuple[float, float], leg: int | None = None):
        super().__init__(message)
        self.kind = kind
        self.interval = (float(interval[0]), float(interval[1]))
        self.leg = leg


class OutputError(RrcRrsError, OSError):
    """An output file or folder could not be written, or is locked by another run.

    Attributes:
        path: the file or folder concerned.
    """

    path: Path

    def __init__(self, message: str, *, path: str | os.PathLike[str]):
        super().__init__(message)
        self.path = Path(path)


class ViewerError(RrcRrsError, RuntimeError):
    """The meshcat server could not start, answer, or bind the requested address.

    Attributes:
        port: the HTTP port that was asked for and is taken, else None.
    """

    port: int | None

    def __init__(self, message: str, *, port: int | None = None):
        super().__init__(message)
        self.port = port


__all__ = [*_generic.__all__, "OutputError", "SingularMotionError", "UnreachablePoseError", "ViewerError", "WorkingModeError", "unknown_name_message"]
