"""A generic closed-loop layer: load a URDF + closures file, assemble, and compute constrained dynamics.

It knows nothing of any particular mechanism (the 2-RRC/1-RRS is built on it,
in ``rrc_rrs_pin.model``). Only a fixed base is supported.
"""

from ._assembly import (
    Assembly,
    assemble,
    consistent_acceleration,
    consistent_velocity,
    project_configuration,
)
from ._closures import (
    MobilityReport,
    closure_drift,
    closure_jacobian,
    closure_residual,
    internal_modes,
    mobility_report,
    numerical_rank,
    residual_and_jacobian,
    velocity_basis,
)
from ._errors import (
    ClosureError,
    ForwardDynamicsError,
    ParameterError,
    RrcRrsError,
    SimulationError,
    SingularConfigurationError,
)
from ._mechanism import Mechanism, build_mechanism, frame_id, joint_id, load_mechanism
from ._spec import Closure, ClosureSpec

__all__ = [
    "Assembly",
    "Closure",
    "ClosureError",
    "ClosureSpec",
    "ForwardDynamicsError",
    "Mechanism",
    "MobilityReport",
    "ParameterError",
    "RrcRrsError",
    "SimulationError",
    "SingularConfigurationError",
    "assemble",
    "build_mechanism",
    "closure_drift",
    "closure_jacobian",
    "closure_residual",
    "consistent_acceleration",
    "consistent_velocity",
    "frame_id",
    "internal_modes",
    "joint_id",
    "load_mechanism",
    "mobility_report",
    "numerical_rank",
    "project_configuration",
    "residual_and_jacobian",
    "velocity_basis",
]
