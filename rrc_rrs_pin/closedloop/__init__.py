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
    "_assembly": ("Assembly", "assemble", "consistent_acceleration", "consistent_velocity", "project_configuration"),
    "_closures": (
        "MobilityReport", "actuation_bases", "closure_drift", "closure_jacobian", "closure_residual",
        "internal_modes", "mobility_report", "numerical_rank", "residual_and_jacobian", "velocity_basis",
    ),
    "_events": ("GIMBAL_TOLERANCE", "SINGULARITY_TOLERANCE", "SingularityError", "SingularityEvent", "SingularityWatch"),
    "_floating": ("BASE_COMPONENTS", "FloatingInverseDynamics", "assemble_floating", "base_prescribed", "floating_inverse_dynamics"),
    "_forward": ("DynamicsSolver", "ForwardDynamics", "forward_dynamics", "kkt_acceleration", "solver_for"),
    "_inverse": ("InverseDynamics", "TrajectoryInverseDynamics", "inverse_dynamics", "trajectory_inverse_dynamics"),
    "_mechanism": ("Mechanism", "ROOTS", "build_mechanism", "frame_id", "joint_id", "load_mechanism", "mechanism_from_model"),
    "_mjcf_import": ("MjcfMechanism", "MujocoCoordinates", "load_mjcf"),
    "_simplify": ("RevoluteBall", "merge_revolute_balls", "revolute_balls"),
    "_simulate": ("BAUMGARTE_GAINS", "METHODS", "STABILISATIONS", "Simulation", "TorqueLaw", "mechanical_energy", "simulate"),
    "_spec": ("CLOSURE_KINDS", "Closure", "ClosureSpec"),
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
    from ._events import GIMBAL_TOLERANCE, SINGULARITY_TOLERANCE, SingularityError, SingularityEvent, SingularityWatch
    from ._floating import BASE_COMPONENTS, FloatingInverseDynamics, assemble_floating, base_prescribed, floating_inverse_dynamics
    from ._forward import DynamicsSolver, ForwardDynamics, forward_dynamics, kkt_acceleration, solver_for
    from ._inverse import InverseDynamics, TrajectoryInverseDynamics, inverse_dynamics, trajectory_inverse_dynamics
    from ._mechanism import ROOTS, Mechanism, build_mechanism, frame_id, joint_id, load_mechanism, mechanism_from_model
    from ._mjcf_import import MjcfMechanism, MujocoCoordinates, load_mjcf
    from ._simplify import RevoluteBall, merge_revolute_balls, revolute_balls
    from ._simulate import BAUMGARTE_GAINS, METHODS, STABILISATIONS, Simulation, TorqueLaw, mechanical_energy, simulate
    from ._spec import CLOSURE_KINDS, Closure, ClosureSpec

__all__ = [
    "Assembly",
    "BASE_COMPONENTS",
    "BAUMGARTE_GAINS",
    "CLOSURE_KINDS",
    "Closure",
    "ClosureError",
    "ClosureSpec",
    "DynamicsSolver",
    "FloatingInverseDynamics",
    "ForwardDynamics",
    "ForwardDynamicsError",
    "GIMBAL_TOLERANCE",
    "InverseDynamics",
    "METHODS",
    "Mechanism",
    "MjcfMechanism",
    "MobilityReport",
    "MujocoCoordinates",
    "ParameterError",
    "ROOTS",
    "RevoluteBall",
    "ClosedLoopError",
    "SINGULARITY_TOLERANCE",
    "STABILISATIONS",
    "Simulation",
    "SimulationError",
    "SingularConfigurationError",
    "SingularityError",
    "SingularityEvent",
    "SingularityWatch",
    "TorqueLaw",
    "TrajectoryInverseDynamics",
    "actuation_bases",
    "assemble",
    "assemble_floating",
    "base_prescribed",
    "build_mechanism",
    "closure_drift",
    "closure_jacobian",
    "closure_residual",
    "consistent_acceleration",
    "consistent_velocity",
    "floating_inverse_dynamics",
    "forward_dynamics",
    "frame_id",
    "internal_modes",
    "inverse_dynamics",
    "joint_id",
    "kkt_acceleration",
    "load_mechanism",
    "load_mjcf",
    "mechanical_energy",
    "mechanism_from_model",
    "merge_revolute_balls",
    "mobility_report",
    "numerical_rank",
    "project_configuration",
    "residual_and_jacobian",
    "revolute_balls",
    "simulate",
    "solver_for",
    "trajectory_inverse_dynamics",
    "velocity_basis",
]
