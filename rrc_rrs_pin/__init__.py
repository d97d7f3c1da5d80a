"""rrc_rrs_pin: closed-loop mechanisms on Pinocchio, and the 2-RRC/1-RRS parallel manipulator.

The names a user needs, importable from the package itself::

    from rrc_rrs_pin import load_mechanism, assemble, inverse_dynamics

- any closed-loop mechanism: ``load_mechanism`` (with no arguments, the
  paper's 2-RRC/1-RRS), and from ``rrc_rrs_pin.closedloop`` ``assemble``,
  ``inverse_dynamics``, ``forward_dynamics``, ``simulate``;
- the 2-RRC/1-RRS: ``rrc_rrs_mechanism``, ``Parameters``, ``WorkingMode``,
  ``inverse_kinematics``, ``forward_kinematics``, ``CycloidTrajectory``,
  ``PeriodicScreening``, ``sample_times``, ``driving_torques``,
  ``generalized_inertia``;
- ``ClosedLoopError``, the base of every error the library raises
  (``RrcRrsError``, derived from it, marks the 2-RRC/1-RRS's own).

Each name is imported on first use, so ``import rrc_rrs_pin`` stays cheap
(no Pinocchio) for a command line that only prints its ``--help``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .closedloop._lazy import lazy_attributes as _lazy_attributes  # the closed-loop layer is cheap to import: its names are lazy too

__version__ = "0.3.0"

_EXPORTS = {
    "load_mechanism": "rrc_rrs.model",
    "assemble": "closedloop",
    "inverse_dynamics": "closedloop",
    "forward_dynamics": "closedloop",
    "simulate": "closedloop",
    "rrc_rrs_mechanism": "rrc_rrs.model",
    "Parameters": "rrc_rrs.parameters",
    "WorkingMode": "rrc_rrs.working_modes",
    "inverse_kinematics": "rrc_rrs.kinematics",
    "forward_kinematics": "rrc_rrs.kinematics",
    "CycloidTrajectory": "rrc_rrs.trajectory",
    "PeriodicScreening": "rrc_rrs.trajectory",
    "sample_times": "rrc_rrs.trajectory",
    "driving_torques": "rrc_rrs.dynamics",
    "generalized_inertia": "rrc_rrs.dynamics",
    "ClosedLoopError": "errors",
    "RrcRrsError": "errors",
}
"""Each public name and the submodule that defines it."""

__all__ = ["__version__", *_EXPORTS]


__getattr__, __dir__ = _lazy_attributes(__name__, _EXPORTS, globals())


if TYPE_CHECKING:  # for type checkers and IDEs; never run
    from .closedloop import assemble, forward_dynamics, inverse_dynamics, simulate
    from .rrc_rrs.dynamics import driving_torques, generalized_inertia
    from .errors import ClosedLoopError, RrcRrsError
    from .rrc_rrs.kinematics import forward_kinematics, inverse_kinematics
    from .rrc_rrs.model import load_mechanism, rrc_rrs_mechanism
    from .rrc_rrs.parameters import Parameters
    from .rrc_rrs.trajectory import CycloidTrajectory, PeriodicScreening, sample_times
    from .rrc_rrs.working_modes import WorkingMode
