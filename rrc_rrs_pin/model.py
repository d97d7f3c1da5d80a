"""URDF plus closures file -> Pinocchio model, loop constraints and actuation map.

The builder is generic: it reads joint and frame names from the closures file
and looks each one up once, so it works for any URDF and closures file, not
only this mechanism's.
"""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path

import numpy as np
import pinocchio as pin

from .tomlfile import read_toml
from .errors import ParameterError, unknown_name_message
from .parameters import Parameters
from .resources import CLOSURES_PATH, URDF_PATH
from .urdf import generate_urdf

log = logging.getLogger(__name__)

CLOSURE_KINDS = {"3d": 3, "6d": 6}
"""Rows of each closure kind: a 3D point contact (spherical joint) or a 6D weld."""


@dataclasses.dataclass(frozen=True)
class Closure:
    """One loop closure: two tree frames that the real mechanism holds together.

    Attributes:
        name: a label for messages and reaction wrenches.
        kind: "3d" keeps the two origins together; "6d" welds the two frames.
        frame1, frame2: the frame names; the reaction wrench acts on frame1's body.
    """

    name: str
    kind: str
    frame1: str
    frame2: str

    @property
    def rows(self) -> int:
        """Constraint rows of this closure: 3 or 6."""
        return CLOSURE_KINDS[self.kind]


@dataclasses.dataclass(frozen=True)
class ClosureSpec:
    """The contents of a closures file: the closures and the actuated joints."""

    closures: tuple[Closure, ...]
    actuated: tuple[str, ...]

    @classmethod
    def from_toml(cls, path: str | Path) -> ClosureSpec:
        """Read a closures file (see urdf/rrc_rrs.closures.toml for the format).

        Raises:
            ParameterError: when the file is unreadable or malformed.
        """
        path = Path(path)
        data = read_toml(path, "closures file")
        return cls.from_mapping(data, source=str(path))

    @classmethod
    def from_mapping(cls, data: dict, *, source: str = "closures") -> ClosureSpec:
        """Build from the parsed TOML mapping; raises ParameterError naming the bad entry."""
        actuated = data.get("actuated")
        if not isinstance(actuated, list) or not actuated or not all(isinstance(a, str) for a in actuated):
            raise ParameterError(f"{source}: 'actuated' must be a non-empty list of joint names")
        entries = data.get("closure", [])
        if not isinstance(entries, list):
            raise ParameterError(f"{source}: 'closure' must be an array of tables ([[closure]])")
        closures = []
        for k, entry in enumerate(entries):
            missing = [key for key in ("name", "kind", "frame1", "frame2") if key not in entry]
            if missing:
                raise ParameterError(f"{source}: closure #{k + 1} lacks {', '.join(missing)}")
            if entry["kind"] not in CLOSURE_KINDS:
                raise ParameterError(
                    f"{source}: closure '{entry['name']}' has kind {entry['kind']!r}; valid kinds: 3d, 6d"
                )
            closures.append(Closure(str(entry["name"]), entry["kind"], str(entry["frame1"]), str(entry["frame2"])))
        return cls(tuple(closures), tuple(actuated))


@dataclasses.dataclass(frozen=True, eq=False)
class Mechanism:
    """A closed-loop mechanism: a Pinocchio tree, its closures and its actuated joints.

    Attributes:
        model: the spanning tree.
        visual_model: the URDF visuals, for meshcat.
        closures: the loop closures, in the order of the constraint rows.
        frame_pairs: (frame1_id, frame2_id) of each closure.
        constraint_models: the closures as Pinocchio RigidConstraintModels
            (LOCAL), for lcaba and constraintDynamics.
        actuated: the actuated joint names.
        actuated_v: their velocity indices, shape (na,).
        passive_v: the other velocity indices, shape (nv - na,).
        params: the parameters the URDF was generated from, if any.
        urdf: the URDF text.
    """

    model: pin.Model
    visual_model: pin.GeometryModel
    closures: tuple[Closure, ...]
    frame_pairs: tuple[tuple[int, int], ...]
    constraint_models: pin.StdVec_RigidConstraintModel
    actuated: tuple[str, ...]
    actuated_v: np.ndarray
    passive_v: np.ndarray
    params: Parameters | None
    urdf: str

    @property
    def constraint_rows(self) -> int:
        """Total closure rows m (9 here: a 3D point and a 6D weld)."""
        return sum(c.rows for c in self.closures)

    def create_data(self) -> pin.Data:
        """A fresh Pinocchio Data for the tree."""
        return self.model.createData()

    def create_constraint_datas(self) -> pin.StdVec_RigidConstraintData:
        """Fresh constraint datas matching ``constraint_models``."""
        return pin.StdVec_RigidConstraintData([cm.createData() for cm in self.constraint_models])

    def frame_id(self, name: str) -> int:
        """Frame id of ``name``; raises ParameterError listing the valid names."""
        return frame_id(self.model, name)

    def joint_index_q(self, name: str) -> int:
        """Configuration index of a one-dimensional joint."""
        return self.model.joints[joint_id(self.model, name)].idx_q

    def joint_index_v(self, name: str) -> int:
        """Velocity index of a one-dimensional joint."""
        return self.model.joints[joint_id(self.model, name)].idx_v

    @property
    def selection(self) -> np.ndarray:
        """S, shape (na, nv): picks the actuated velocities, theta_dot = S v."""
        S = np.zeros((len(self.actuated_v), self.model.nv))
        S[np.arange(len(self.actuated_v)), self.actuated_v] = 1.0
        return S


def frame_id(model: pin.Model, name: str) -> int:
    """Frame id of ``name`` in ``model``; ParameterError with the closest valid name if missing."""
    if not model.existFrame(name):
        raise ParameterError(unknown_name_message("frame", name, [f.name for f in model.frames]))
    return model.getFrameId(name)


def joint_id(model: pin.Model, name: str) -> int:
    """Joint id of ``name`` in ``model``; ParameterError with the closest valid name if missing."""
    if not model.existJointName(name):
        raise ParameterError(unknown_name_message("joint", name, list(model.names)[1:]))
    return model.getJointId(name)


def build_mechanism(
    urdf: str,
    closures: ClosureSpec,
    *,
    package_dirs: list[str] | None = None,
    params: Parameters | None = None,
) -> Mechanism:
    """Build a Mechanism from URDF text and a closure spec.

    Args:
        urdf: the URDF text of the spanning tree.
        closures: the closures and actuated joints.
        package_dirs: folders to resolve ``package://`` meshes in.
        params: the parameters the URDF came from, kept for reference.

    Raises:
        ParameterError: when a frame or joint named in ``closures`` is missing,
            or an actuated joint is not one-dimensional.
    """
    model = pin.buildModelFromXML(urdf)
    if params is not None:
        # Pinocchio defaults to 9.81; the paper's tables use params.g (9.8).
        model.gravity = pin.Motion(np.array([0.0, 0.0, -params.g]), np.zeros(3))
    visual_model = pin.buildGeomFromUrdfString(model, urdf, pin.GeometryType.VISUAL, package_dirs=package_dirs or [])
    pairs, cmodels = [], []
    for closure in closures.closures:
        f1, f2 = frame_id(model, closure.frame1), frame_id(model, closure.frame2)
        frame1, frame2 = model.frames[f1], model.frames[f2]
        kind = pin.ContactType.CONTACT_3D if closure.kind == "3d" else pin.ContactType.CONTACT_6D
        cm = pin.RigidConstraintModel(
            kind, model, frame1.parentJoint, frame1.placement, frame2.parentJoint, frame2.placement, pin.ReferenceFrame.LOCAL
        )
        cm.name = closure.name
        pairs.append((f1, f2))
        cmodels.append(cm)
    actuated_v = []
    for name in closures.actuated:
        joint = model.joints[joint_id(model, name)]
        if joint.nv != 1:
            raise ParameterError(f"actuated joint '{name}' has {joint.nv} velocities; only 1-DOF joints can be actuated")
        actuated_v.append(joint.idx_v)
    actuated_v = np.array(actuated_v, dtype=int)
    passive_v = np.setdiff1d(np.arange(model.nv), actuated_v)
    return Mechanism(
        model=model,
        visual_model=visual_model,
        closures=closures.closures,
        frame_pairs=tuple(pairs),
        constraint_models=pin.StdVec_RigidConstraintModel(cmodels),
        actuated=closures.actuated,
        actuated_v=actuated_v,
        passive_v=passive_v,
        params=params,
        urdf=urdf,
    )


def rrc_rrs_mechanism(params: Parameters | None = None) -> Mechanism:
    """The 2-RRC/1-RRS mechanism: the shipped URDF, or one generated for ``params``.

    Args:
        params: the mechanism's parameters; None loads the committed
            urdf/rrc_rrs.urdf of the paper's example.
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
    return build_mechanism(urdf, ClosureSpec.from_toml(CLOSURES_PATH), params=params)


def load_mechanism(params: Parameters | None = None) -> Mechanism:
    """The 2-RRC/1-RRS mechanism (kept for existing callers; see :func:`rrc_rrs_mechanism`)."""
    return rrc_rrs_mechanism(params)
