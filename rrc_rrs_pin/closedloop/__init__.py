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
from ._errors import *  # noqa: F403 -- the exception family, listed in _errors.__all__
from ._forward import DynamicsSolver, ForwardDynamics, forward_dynamics, kkt_acceleration, solver_for
from ._inverse import InverseDynamics, TrajectoryInverseDynamics, inverse_dynamics, trajectory_inverse_dynamics
from ._mechanism import Mechanism, build_mechanism, frame_id, joint_id, load_mechanism
from ._simulate import BAUMGARTE_GAINS, STABILISATIONS, Simulation, TorqueLaw, mechanical_energy, simulate
from ._spec import Closure, ClosureSpec

__all__ = [
    "Assembly",
    "BAUMGARTE_GAINS",
    "Closure",
    "ClosureError",
    "ClosureSpec",
    "DynamicsSolver",
    "ForwardDynamics",
    "ForwardDynamicsError",
    "InverseDynamics",
    "Mechanism",
    "MobilityReport",
    "ParameterError",
    "RrcRrsError",
    "STABILISATIONS",
    "Simulation",
    "SimulationError",
    "SingularConfigurationError",
    "TorqueLaw",
    "TrajectoryInverseDynamics",
    "actuation_bases",
    "assemble",
    "build_mechanism",
    "closure_drift",
    "closure_jacobian",
    "closure_residual",
    "consistent_acceleration",
    "consistent_velocity",
    "forward_dynamics",
    "frame_id",
    "internal_modes",
    "inverse_dynamics",
    "joint_id",
    "kkt_acceleration",
    "load_mechanism",
    "mechanical_energy",
    "mobility_report",
    "numerical_rank",
    "project_configuration",
    "residual_and_jacobian",
    "simulate",
    "solver_for",
    "trajectory_inverse_dynamics",
    "velocity_basis",
]
