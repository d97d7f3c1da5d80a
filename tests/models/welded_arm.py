"""A second closed chain: example-robot-data's xArm7 with its hand welded to the world.

Welding a 7-joint arm's hand leaves a 1-DOF self-motion. Actuating the first
joint makes it a closed-loop mechanism of the same kind as the 2-RRC/1-RRS,
built by the same generic builder from a URDF and a closure spec. It is a
test fixture: example-robot-data is a test dependency only.
"""

from __future__ import annotations

import importlib.metadata
from pathlib import Path

import numpy as np
import pinocchio as pin

from rrc_rrs_pin.closedloop import Closure, ClosureSpec, Mechanism, ClosedLoopError, build_mechanism

HAND_LINK = "link7"
ACTUATED_JOINT = "joint1"


def example_robot_data_share() -> Path:
    """The ``share`` folder of the example-robot-data wheel (it has no Python module)."""
    try:
        share = Path(importlib.metadata.distribution("example-robot-data").locate_file("cmeel.prefix/share"))
    except importlib.metadata.PackageNotFoundError:
        raise ClosedLoopError("example-robot-data is not installed; pip install example-robot-data") from None
    return share


def welded_arm(q0: np.ndarray | None = None) -> tuple[Mechanism, np.ndarray]:
    """Build the xArm7 with ``link7`` welded to a world frame where it sits at ``q0``.

    Args:
        q0: the assembly configuration, shape (7,); default a bent, non-singular pose.

    Returns:
        The mechanism (actuated: ``joint1``) and q0, which closes its loop.
    """
    share = example_robot_data_share()
    path = share / "example-robot-data/robots/xarm_description/urdf/xarm7.urdf"
    urdf = path.read_text()
    model = pin.buildModelFromXML(urdf)
    q0 = np.array([0.3, -0.4, 0.2, 0.9, -0.3, 1.1, 0.4]) if q0 is None else np.asarray(q0, dtype=float)
    data = model.createData()
    pin.framesForwardKinematics(model, data, q0)
    oMh = data.oMf[model.getFrameId(HAND_LINK)]
    rpy = pin.rpy.matrixToRpy(oMh.rotation)
    anchor = (
        '<link name="hand_anchor"/>'
        '<joint name="hand_anchor_mount" type="fixed"><parent link="world"/><child link="hand_anchor"/>'
        f'<origin xyz="{" ".join(repr(float(x)) for x in oMh.translation)}" rpy="{" ".join(repr(float(x)) for x in rpy)}"/></joint>'
    )
    urdf = urdf.replace("</robot>", anchor + "</robot>")
    spec = ClosureSpec((Closure("hand_weld", "6d", HAND_LINK, "hand_anchor"),), (ACTUATED_JOINT,))
    return build_mechanism(urdf, spec, visuals=False), q0
