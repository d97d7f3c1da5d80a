"""A generic closed-loop layer: load a URDF + closures file, assemble, and compute constrained dynamics.

It knows nothing of any particular mechanism (the 2-RRC/1-RRS is built on it,
in ``rrc_rrs_pin.rrc_rrs``). A mechanism comes from a URDF + closures file,
a Gepetto ``robot.yaml`` or an MJCF, on a fixed or a floating base.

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
    "_assembly": ("assemble", "Assembly", "consistent_acceleration", "consistent_velocity", "project_configuration"),
    "_batched": ("default_threads", "DynamicsWorkspace", "generalized_inertia"),
    "_closures": (
        "actuation_bases", "closure_drift", "closure_jacobian", "closure_residual", "internal_modes", "mobility_report",
        "MobilityReport", "numerical_rank", "residual_and_jacobian", "velocity_basis",
    ),
    "_coordinates": ("ActuatedCoordinates", "Coordinates", "Point"),
    "_events": ("GIMBAL_TOLERANCE", "SINGULARITY_TOLERANCE", "SingularityError", "SingularityEvent", "SingularityWatch"),
    "_floating": (
        "assemble_floating", "BASE_COMPONENTS", "base_prescribed", "floating_inverse_dynamics", "FloatingInverseDynamics",
    ),
    "_forward": ("DynamicsSolver", "forward_dynamics", "ForwardDynamics", "kkt_acceleration"),
    "_gains": ("check_gains", "DEFAULT_TORQUE_HEADROOM", "gain_sweep", "GainSweep", "score_gains"),
    "_guards": ("check_work", "require_consistent_state", "STATE_TOLERANCE"),
    "_integrators": ("DOPRI5", "EULER", "HEUN2", "MIDPOINT", "RK3", "RK4", "rk_step", "Tableau", "TABLEAUS"),
    "_inverse": (
        "batched_inverse_dynamics", "inverse_dynamics", "InverseDynamics", "trajectory_inverse_dynamics",
        "TrajectoryInverseDynamics",
    ),
    "_laws": ("FeedForwardPD", "grid_position"),
    "_loading": ("load_mechanism",),
    "_mechanism": ("build_mechanism", "frame_id", "joint_id", "Mechanism", "mechanism_from_model", "MechanismData", "ROOTS"),
    "_mjcf_export": ("mjcf_twin", "MjcfTwin"),
    "_mjcf_import": ("load_mjcf", "MjcfMechanism", "MujocoCoordinates"),
    "_motion": ("actuated_motion", "Motion"),
    "_placeholders": ("render_template",),
    "_reduced": (
        "check_simulation_options", "check_work_size", "MAX_VALUES", "ReducedSimulation", "ReducedTerms", "simulate_reduced",
    ),
    "_rollout": ("ReducedRollout", "rollout"),
    "_simplify": ("merge_revolute_balls", "revolute_balls", "RevoluteBall"),
    "_simulate": ("BAUMGARTE_GAINS", "mechanical_energy", "METHODS", "simulate", "Simulation", "STABILISATIONS", "TorqueLaw"),
    "_spec": ("Closure", "CLOSURE_KINDS", "ClosureSpec"),
    "_task": ("COORDINATES", "PoseIndices", "Task", "TaskKinematics", "TaskPose"),
    "_template": ("load_template", "MassRule", "Template", "TemplateParameter"),
    "_trajectory": ("Cycloid", "task_motion", "task_rates", "task_rates_many", "TaskMotion"),
    "_workspace": ("Branch", "grid_axes", "grid_poses", "motion_margin", "MotionMargin", "task_map", "TaskMap", "TaskMapper"),
}  # fmt: skip
"""The submodule that defines each lazily imported public name."""

_MODULE_OF = {name: module for module, names in _EXPORTS.items() for name in names}


__getattr__, __dir__ = _lazy_attributes(__name__, _MODULE_OF, globals())


if TYPE_CHECKING:  # for type checkers and IDEs; never run
    from ._assembly import Assembly, assemble, consistent_acceleration, consistent_velocity, project_configuration
    from ._batched import DynamicsWorkspace, default_threads, generalized_inertia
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
    from ._coordinates import ActuatedCoordinates, Coordinates, Point
    from ._events import GIMBAL_TOLERANCE, SINGULARITY_TOLERANCE, SingularityError, SingularityEvent, SingularityWatch
    from ._floating import BASE_COMPONENTS, FloatingInverseDynamics, assemble_floating, base_prescribed, floating_inverse_dynamics
    from ._forward import DynamicsSolver, ForwardDynamics, forward_dynamics, kkt_acceleration
    from ._gains import DEFAULT_TORQUE_HEADROOM, GainSweep, check_gains, gain_sweep, score_gains
    from ._guards import STATE_TOLERANCE, check_work, require_consistent_state
    from ._integrators import DOPRI5, EULER, HEUN2, MIDPOINT, RK3, RK4, TABLEAUS, Tableau, rk_step
    from ._inverse import (
        InverseDynamics,
        TrajectoryInverseDynamics,
        batched_inverse_dynamics,
        inverse_dynamics,
        trajectory_inverse_dynamics,
    )
    from ._laws import FeedForwardPD, grid_position
    from ._loading import load_mechanism
    from ._mechanism import ROOTS, Mechanism, MechanismData, build_mechanism, frame_id, joint_id, mechanism_from_model
    from ._mjcf_export import MjcfTwin, mjcf_twin
    from ._mjcf_import import MjcfMechanism, MujocoCoordinates, load_mjcf
    from ._motion import Motion, actuated_motion
    from ._placeholders import render_template
    from ._reduced import MAX_VALUES, ReducedSimulation, ReducedTerms, check_simulation_options, check_work_size, simulate_reduced
    from ._rollout import ReducedRollout, rollout
    from ._simplify import RevoluteBall, merge_revolute_balls, revolute_balls
    from ._simulate import BAUMGARTE_GAINS, METHODS, STABILISATIONS, Simulation, TorqueLaw, mechanical_energy, simulate
    from ._spec import CLOSURE_KINDS, Closure, ClosureSpec
    from ._task import COORDINATES, PoseIndices, Task, TaskKinematics, TaskPose
    from ._template import MassRule, Template, TemplateParameter, load_template
    from ._trajectory import Cycloid, TaskMotion, task_motion, task_rates, task_rates_many
    from ._workspace import Branch, MotionMargin, TaskMap, TaskMapper, grid_axes, grid_poses, motion_margin, task_map

from ._errors import __all__ as _error_names  # noqa: E402

__all__ = sorted([*_error_names, *_MODULE_OF])
