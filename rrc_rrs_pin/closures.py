"""The closure kinematics of ``rrc_rrs_pin.closedloop``, under the names of the first release.

Each closure is described once, as a Pinocchio constraint model (see
``rrc_rrs_pin.closedloop._closures``); this module only re-exports.
"""

from .closedloop import (
    Assembly as Projection,
    MobilityReport,
    closure_drift,
    closure_jacobian,
    closure_residual,
    consistent_acceleration,
    internal_modes,
    mobility_report,
    numerical_rank,
    project_configuration,
    velocity_basis,
)

__all__ = [
    "MobilityReport",
    "Projection",
    "closure_drift",
    "closure_jacobian",
    "closure_residual",
    "consistent_acceleration",
    "internal_modes",
    "mobility_report",
    "numerical_rank",
    "project_configuration",
    "velocity_basis",
]
