"""The 2-RRC/1-RRS as a closed-loop Mechanism: its URDF and closures file through the generic loader.

The tree, its closures and its actuation are data (urdf/rrc_rrs.urdf and
urdf/rrc_rrs.closures.toml); this module only adds the parameters the URDF
was generated from and the paper's gravity, and says when the paper's
platform inertia is not physical.
"""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..closedloop import Closure, ClosureSpec, Mechanism, build_mechanism, frame_id, joint_id
from ..closedloop import load_mechanism as load_closed_loop
from .parameters import Parameters
from ..resources import CLOSURES_PATH, URDF_DIR, URDF_PATH
from .urdf import generate_urdf

log = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True, eq=False)
class RrcRrsMechanism(Mechanism):
    """The 2-RRC/1-RRS: a Mechanism that also knows the parameters its URDF came from.

    Attributes:
        params: the mechanism's parameters (lengths, masses, inertias, g).
    """

    params: Parameters | None = None


def rrc_rrs_mechanism(params: Parameters | None = None, *, visuals: bool = True) -> RrcRrsMechanism:
    """The 2-RRC/1-RRS mechanism: the shipped URDF, or one generated for ``params``.

    Args:
        params: the mechanism's parameters; None loads the committed
            urdf/rrc_rrs.urdf of the paper's example.
        visuals: load the URDF visuals (they are primitives: no mesh files).
    """
    if params is None:
        params, urdf = Parameters(), URDF_PATH.read_text()
    else:
        urdf = generate_urdf(params)
    if not params.platform_inertia_is_physical:
        # Only Jx enters this mechanism's dynamics, so the paper's values are kept.
        log.warning(
            "platform inertia (Jx, Jy, Jz) = (%g, %g, %g) kg m^2 breaks the triangle inequality "
            "(no real body has it); harmless here, since the platform rotates about X only",
            params.Jx, params.Jy, params.Jz,
        )
    mech = build_mechanism(
        urdf,
        ClosureSpec.from_toml(CLOSURES_PATH),
        package_dirs=[str(URDF_DIR)],
        visuals=visuals,
        mechanism_class=RrcRrsMechanism,
        params=params,
    )
    # Pinocchio defaults to 9.81; the paper's tables use params.g (9.8).
    mech.model.gravity = pin.Motion(np.array([0.0, 0.0, -params.g]), np.zeros(3))
    return mech


def load_mechanism(
    description: str | Path | Parameters | None = None,
    closures: str | Path | None = None,
    **options,
) -> Mechanism:
    """Load a closed-loop mechanism (``closedloop.load_mechanism``); with no arguments, the paper's 2-RRC/1-RRS.

    Args:
        description: a URDF or an MJCF file; None (with ``closures`` None)
            loads the paper's mechanism. A Parameters instance builds the
            2-RRC/1-RRS for those parameters, as in the first release.
        closures: path to a closures TOML or a Gepetto-style robot.yaml
            (None for an MJCF).
        options: ``closedloop.load_mechanism``'s keywords (package_dirs,
            visuals, root, merge_ball_joints, parameters); the paper's
            mechanism takes ``visuals`` only.

    Raises:
        ParameterError: a missing file or name, a malformed closures file, or
            a URDF without its closures file.
    """
    from ..errors import ParameterError

    if isinstance(description, Parameters) or description is None:
        extra = sorted(set(options) - {"visuals"})
        if extra:
            raise ParameterError(f"the paper's mechanism takes visuals= only, not {', '.join(extra)}")
        if closures is not None:
            raise ParameterError("closures given without a URDF: pass load_mechanism(urdf, closures), or neither for the paper's mechanism")
        return rrc_rrs_mechanism(description, visuals=options.get("visuals", True))
    return load_closed_loop(description, closures, **options)


__all__ = [
    "Closure",
    "ClosureSpec",
    "Mechanism",
    "RrcRrsMechanism",
    "build_mechanism",
    "frame_id",
    "joint_id",
    "load_mechanism",
    "rrc_rrs_mechanism",
]
