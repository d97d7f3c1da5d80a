"""A generic closed-loop layer: load a URDF + closures file, assemble, and compute constrained dynamics.

It knows nothing of any particular mechanism (the 2-RRC/1-RRS is built on it,
in ``rrc_rrs_pin.rrc_rrs.model``). Only a fixed base is supported.

Each name is imported on first use (PEP 562), so that importing the
exception family (``_errors``, which ``rrc_rrs_pin.errors`` re-exports)
does not load Pinocchio: a front-end can check its input and fork helpers
before paying for it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ._errors import *  # noqa: F403 -- the exception family, listed in _errors.__all__; cheap, so eager
from ._lazy import lazy_attributes as _lazy_attributes

_EXPORTS = {
    "_assembly": ("Assembly", "assemble", "consistent_acceleration", "consistent_velocity", "project_configuration"),
    "_closures": (
        "MobilityReport", "actuation_bases", "closure_drift", "closure_jacobian", "closure_residual",
        "internal_modes", "mobility_report", "numerical_rank", "residual_and_jacobian", "velocity_basis",
    ),
    "_forward": ("DynamicsSolver", "ForwardDynamics", "forward_dynamics", "kkt_acceleration", "solver_for"),
    "_inverse": ("InverseDynamics", "TrajectoryInverseDynamics", "inverse_dynamics", "trajectory_inverse_dynamics"),
    "_mechanism": ("Mechanism", "build_mechanism", "frame_id", "joint_id", "load_mechanism"),
    "_simulate": ("BAUMGARTE_GAINS", "STABILISATIONS", "Simulation", "TorqueLaw", "mechanical_energy", "simulate"),
    "_spec": ("Closure", "ClosureSpec"),
    "_task": ("COORDINATES", "PoseIndices", "Task", "TaskKinematics", "TaskPose"),
    "_template": ("MassRule", "Template", "TemplateParameter", "load_template", "render_template"),
    "_trajectory": ("Cycloid", "TaskMotion", "task_motion", "task_rates"),
    "_workspace": ("Branch", "MotionMargin", "TaskMap", "TaskMapper", "grid_axes", "grid_poses", "motion_margin", "task_map"),
}  # fmt: skip
"""The submodule that defines each lazily imported public name."""

_MODULE_OF = {name: module for module, names in _EXPORTS.items() for name in names}


__getattr__, __dir__ = _lazy_attributes(__name__, _MODULE_OF, globals())


if TYPE_CHECKING:  # for type checkers and IDEs; never run
    from ._assembly import (
        Assembly,
        assemble,
        consistent_acceleration,
        consistent_velocity,
        project_configuration,
    )
    from ._closures import (
        MobilityReport,
        actuation_bases,
        closure_drift,
        closure_jacobian,
        closure_residual,
        internal_modes,
        mobility_report,
        numerical_rank,
        residual_and_jacobian,
        velocity_basis,
    )
    from ._forward import DynamicsSolver, ForwardDynamics, forward_dynamics, kkt_acceleration, solver_for
    from ._inverse import InverseDynamics, TrajectoryInverseDynamics, inverse_dynamics, trajectory_inverse_dynamics
    from ._mechanism import Mechanism, build_mechanism, frame_id, joint_id, load_mechanism
    from ._simulate import BAUMGARTE_GAINS, STABILISATIONS, Simulation, TorqueLaw, mechanical_energy, simulate
    from ._spec import Closure, ClosureSpec
    from ._task import COORDINATES, PoseIndices, Task, TaskKinematics, TaskPose
    from ._template import MassRule, Template, TemplateParameter, load_template, render_template
    from ._trajectory import Cycloid, TaskMotion, task_motion, task_rates
    from ._workspace import Branch, MotionMargin, TaskMap, TaskMapper, grid_axes, grid_poses, motion_margin, task_map

__all__ = [
    "actuation_bases",
    "assemble",
    "Assembly",
    "BAUMGARTE_GAINS",
    "Branch",
    "build_mechanism",
    "ClosedLoopError",
    "Closure",
    "closure_drift",
    "closure_jacobian",
    "closure_residual",
    "ClosureError",
    "ClosureSpec",
    "consistent_acceleration",
    "consistent_velocity",
    "COORDINATES",
    "Cycloid",
    "DynamicsSolver",
    "forward_dynamics",
    "ForwardDynamics",
    "ForwardDynamicsError",
    "frame_id",
    "grid_axes",
    "grid_poses",
    "internal_modes",
    "inverse_dynamics",
    "InverseDynamics",
    "joint_id",
    "kkt_acceleration",
    "load_mechanism",
    "load_template",
    "MassRule",
    "mechanical_energy",
    "Mechanism",
    "mobility_report",
    "MobilityReport",
    "motion_margin",
    "MotionMargin",
    "numerical_rank",
    "ParameterError",
    "PoseIndices",
    "project_configuration",
    "render_template",
    "residual_and_jacobian",
    "simulate",
    "Simulation",
    "SimulationError",
    "SingularConfigurationError",
    "solver_for",
    "STABILISATIONS",
    "Task",
    "task_map",
    "task_motion",
    "task_rates",
    "TaskKinematics",
    "TaskMap",
    "TaskMapper",
    "TaskMotion",
    "TaskPose",
    "Template",
    "TemplateParameter",
    "TorqueLaw",
    "trajectory_inverse_dynamics",
    "TrajectoryInverseDynamics",
    "velocity_basis",
]
