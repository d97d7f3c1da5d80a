"""The one exception family of rrc_rrs_pin.

Every error the library raises on bad input derives from :class:`RrcRrsError`,
so a front-end can turn any of them into a single line for the user.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable


class RrcRrsError(Exception):
    """Base class of every error raised by rrc_rrs_pin on bad input or state."""


class ParameterError(RrcRrsError, ValueError):
    """A parameter or configuration value breaks one of its rules."""


class UnreachablePoseError(RrcRrsError, ValueError):
    """A platform pose lies outside the reach of one leg.

    Attributes:
        leg: the leg number, 1 to 3.
        pose: the platform pose (x_p, z_p, gamma) [m, m, rad].
        excess: how far the leg's target lies outside its reach [m].
        time: the trajectory time of the pose [s], when known.
    """

    def __init__(self, message: str, *, leg: int, pose, excess: float, time: float | None = None):
        super().__init__(message)
        self.leg = leg
        self.pose = tuple(float(v) for v in pose)
        self.excess = float(excess)
        self.time = time


class SingularConfigurationError(RrcRrsError, ValueError):
    """The configuration is singular: a leg is stretched or folded, or a Jacobian drops rank."""


class ClosureError(RrcRrsError, RuntimeError):
    """A loop-closure residual stayed above its tolerance.

    Attributes:
        residual: the residual norm reached [m or rad].
        tolerance: the tolerance that was asked for.
    """

    def __init__(self, message: str, *, residual: float, tolerance: float):
        super().__init__(message)
        self.residual = float(residual)
        self.tolerance = float(tolerance)


def unknown_name_message(kind: str, name: str, valid: Iterable[str]) -> str:
    """Return "unknown <kind> 'name'; did you mean 'x'? valid: ..." for a missing name."""
    valid = sorted(valid)
    close = difflib.get_close_matches(name, valid, n=1, cutoff=0.5)
    hint = f"; did you mean '{close[0]}'?" if close else ""
    return f"unknown {kind} '{name}'{hint} (valid: {', '.join(valid)})"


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
        from pathlib import Path  # here, so that this appended class leaves the module's imports alone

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
