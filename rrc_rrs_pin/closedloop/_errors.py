"""The exception family of the closed-loop layer (re-exported by ``rrc_rrs_pin.errors``).

Every error raised on bad input or an unsolvable state derives from
:class:`ClosedLoopError`, so a front-end can turn any of them into one line.
Attributes are declared on each class, with their units, and set by its
constructor: a handler can rely on them.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable
from typing import Any


__all__ = [
    "ClosureError",
    "ForwardDynamicsError",
    "ParameterError",
    "ClosedLoopError",
    "SimulationError",
    "SingularConfigurationError",
]


class ClosedLoopError(Exception):
    """Base class of every error the closed-loop layer raises on bad input or an uncomputable state."""


class ParameterError(ClosedLoopError, ValueError):
    """A parameter, file entry or argument breaks one of its rules."""


class SingularConfigurationError(ClosedLoopError, ValueError):
    """The configuration is singular: the actuators do not fix the motion, or a Jacobian drops rank."""


class ClosureError(ClosedLoopError, RuntimeError):
    """A loop-closure residual stayed above its tolerance.

    Attributes:
        residual: the residual norm reached [m, rad].
        tolerance: the tolerance that was asked for [m, rad].
    """

    residual: float
    tolerance: float

    def __init__(self, message: str, *, residual: float, tolerance: float):
        super().__init__(message)
        self.residual = float(residual)
        self.tolerance = float(tolerance)


class ForwardDynamicsError(ClosedLoopError, RuntimeError):
    """Constrained forward dynamics found no trustworthy acceleration (neither lcaba nor the KKT solve).

    Attributes:
        residual: the equation-of-motion residual of the best answer [N, N m].
    """

    residual: float

    def __init__(self, message: str, *, residual: float):
        super().__init__(message)
        self.residual = float(residual)


class SimulationError(ClosedLoopError, RuntimeError):
    """A simulation stopped before its end; the motion computed so far is kept.

    Attributes:
        time: the start of the step that failed, the last good state's time [s].
        cause: the error that stopped it.
        partial: the simulation up to the last good step (a ``Simulation``).
    """

    time: float
    cause: Exception
    partial: Any

    def __init__(self, message: str, *, time: float, cause: Exception, partial: Any):
        super().__init__(message)
        self.time = float(time)
        self.cause = cause
        self.partial = partial


def unknown_name_message(kind: str, name: str, valid: Iterable[str]) -> str:
    """Return "unknown <kind> 'name'; did you mean 'x'? (valid: ...)" for a missing name."""
    valid = sorted(valid)
    close = difflib.get_close_matches(name, valid, n=1, cutoff=0.5)
    hint = f"; did you mean '{close[0]}'?" if close else ""
    return f"unknown {kind} '{name}'{hint} (valid: {', '.join(valid)})"
