"""URDF + closures file -> Mechanism: the Pinocchio tree, its closures and its actuation.

Every joint and frame named in the closures file is looked up once, here;
the rest of the layer works with the ids and index arrays this builds.
Only a fixed base is supported: the URDF's root link is the world.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pinocchio as pin

from ._errors import ParameterError, unknown_name_message
from ._spec import Closure, ClosureSpec
from ._template import render_template


@dataclasses.dataclass(frozen=True, eq=False)
class Mechanism:
    """A closed-loop mechanism: a Pinocchio tree, its closures and its actuated joints.

    Attributes:
        model: the spanning tree (fixed base).
        visual_model: the URDF visuals for a viewer, or None if loaded without them.
        closures: the loop closures, in the order of the constraint rows.
        frame_pairs: (frame1_id, frame2_id) of each closure.
        constraint_models: the closures as Pinocchio RigidConstraintModels in
            LOCAL axes (frame1's), for lcaba, constraintDynamics and the Jacobian.
        actuated: the actuated joint names, in the order of tau.
        actuated_v: their velocity indices, shape (na,).
        actuated_q: their configuration indices, shape (na,).
        passive_v: the other velocity indices, shape (nv - na,).
        urdf: the URDF text of the tree.

    The closure functions write their placements into scratch constraint
    datas held here, so one Mechanism serves one thread at a time; build one
    per thread to compute in parallel.
    """

    model: pin.Model
    visual_model: pin.GeometryModel | None
    closures: tuple[Closure, ...]
    frame_pairs: tuple[tuple[int, int], ...]
    constraint_models: pin.StdVec_RigidConstraintModel
    actuated: tuple[str, ...]
    actuated_v: np.ndarray
    actuated_q: np.ndarray
    passive_v: np.ndarray
    urdf: str
    # Scratch constraint datas for the closure kinematics (cm.calc writes only
    # placements into them), so that a residual does not allocate.
    _scratch: pin.StdVec_RigidConstraintData = dataclasses.field(default=None, repr=False)

    def __post_init__(self):
        if self._scratch is None:
            object.__setattr__(self, "_scratch", self.create_constraint_datas())

    @property
    def constraint_rows(self) -> int:
        """Total closure rows m."""
        return sum(c.rows for c in self.closures)

    @property
    def attached_to_world(self) -> bool:
        """True when a closure has an end on the universe (joint 0)."""
        return any(cm.joint1_id == 0 or cm.joint2_id == 0 for cm in self.constraint_models)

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
        """Configuration index of a joint (its first coordinate)."""
        return self.model.joints[joint_id(self.model, name)].idx_q

    def joint_index_v(self, name: str) -> int:
        """Velocity index of a joint (its first coordinate)."""
        return self.model.joints[joint_id(self.model, name)].idx_v

    @property
    def selection(self) -> np.ndarray:
        """S, shape (na, nv): picks the actuated velocities, theta_dot = S v."""
        S = np.zeros((len(self.actuated_v), self.model.nv))
        S[np.arange(len(self.actuated_v)), self.actuated_v] = 1.0
        return S

    def actuator_angles(self, q: np.ndarray) -> np.ndarray:
        """theta from tree configurations q, shape (..., nq) -> (..., na)."""
        return np.asarray(q)[..., self.actuated_q]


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


_PER_VELOCITY = (
    "effortLimit", "velocityLimit", "armature", "damping", "friction", "rotorInertia", "rotorGearRatio",
    "lowerDryFrictionLimit", "upperDryFrictionLimit",
)  # fmt: skip
"""Per-velocity joint data that a rewrite carries over for the joints it keeps."""


def _rewrite_spherical(model: pin.Model, names: set[str]) -> pin.Model:
    """A copy of ``model`` whose joints in ``names`` are pin.JointModelSpherical.

    The joints keep their ids, placements and bodies, and the frames are
    copied in order, so frame ids and the visual model stay valid.
    """
    new = pin.Model()
    new.name = model.name
    for jid in range(1, model.njoints):
        name = model.names[jid]
        joint = pin.JointModelSpherical() if name in names else model.joints[jid]
        new_id = new.addJoint(model.parents[jid], joint, model.jointPlacements[jid], name)
        new.appendBodyToJoint(new_id, model.inertias[jid], pin.SE3.Identity())
        if name not in names:
            old, fresh = model.joints[jid], new.joints[new_id]
            for limits in ("lowerPositionLimit", "upperPositionLimit"):
                getattr(new, limits)[fresh.idx_q : fresh.idx_q + fresh.nq] = getattr(model, limits)[old.idx_q : old.idx_q + old.nq]
            for per_velocity in _PER_VELOCITY:
                if hasattr(model, per_velocity):  # names of pin 4.1; older wheels lack some
                    getattr(new, per_velocity)[fresh.idx_v : fresh.idx_v + fresh.nv] = getattr(model, per_velocity)[old.idx_v : old.idx_v + old.nv]
    for frame in list(model.frames)[1:]:
        new.addFrame(pin.Frame(frame), False)
    new.gravity = model.gravity
    return new


def _apply_rewrites(model: pin.Model, visual_model, rewrites: tuple[tuple[str, str], ...]):
    for name, _ in rewrites:
        joint_id(model, name)
    spherical = {name for name, kind in rewrites if kind == "spherical"}
    fixed = [joint_id(model, name) for name, kind in rewrites if kind == "fixed"]
    if spherical:
        model = _rewrite_spherical(model, spherical)
    if fixed:
        reference = pin.neutral(model)
        if visual_model is None:
            model = pin.buildReducedModel(model, fixed, reference)
        else:
            model, visual_model = pin.buildReducedModel(model, visual_model, fixed, reference)
    return model, visual_model


def build_mechanism(
    urdf: str,
    spec: ClosureSpec,
    *,
    package_dirs: list[str] | None = None,
    visuals: bool = True,
    mechanism_class: type[Mechanism] = Mechanism,
    **extra,
) -> Mechanism:
    """Build a Mechanism from URDF text and a closure spec.

    Args:
        urdf: the URDF text of the spanning tree.
        spec: the closures, actuated joints and joint rewrites.
        package_dirs: folders to resolve ``package://`` meshes in.
        visuals: load the URDF visuals (meshes must then be found).
        mechanism_class: a Mechanism subclass to build, for a specialisation.
        **extra: its extra fields.

    Raises:
        ParameterError: when a frame or joint named in ``spec`` is missing, an
            actuated joint is not one-dimensional, or a mesh cannot be found.
    """
    try:
        model = pin.buildModelFromXML(urdf)
    except (RuntimeError, ValueError) as error:
        raise ParameterError(f"the URDF does not parse: {error}") from None
    visual_model = None
    if visuals:
        try:
            visual_model = pin.buildGeomFromUrdfString(model, urdf, pin.GeometryType.VISUAL, package_dirs=package_dirs or [])
        except ValueError as error:
            raise ParameterError(f"{error} (pass package_dirs=[...] to find meshes, or visuals=False)") from None
    model, visual_model = _apply_rewrites(model, visual_model, spec.joint_types)
    pairs, cmodels = [], []
    for closure in spec.closures:
        f1, f2 = frame_id(model, closure.frame1), frame_id(model, closure.frame2)
        frame1, frame2 = model.frames[f1], model.frames[f2]
        if frame1.parentJoint == frame2.parentJoint:
            raise ParameterError(f"closure '{closure.name}' joins two frames of the same body; it closes no loop")
        kind = pin.ContactType.CONTACT_3D if closure.kind == "3d" else pin.ContactType.CONTACT_6D
        cm = pin.RigidConstraintModel(
            kind, model, frame1.parentJoint, frame1.placement, frame2.parentJoint, frame2.placement, pin.ReferenceFrame.LOCAL
        )
        cm.name = closure.name
        pairs.append((f1, f2))
        cmodels.append(cm)
    actuated_v, actuated_q = [], []
    for name in spec.actuated:
        joint = model.joints[joint_id(model, name)]
        if joint.nv != 1 or joint.nq != 1:
            raise ParameterError(f"actuated joint '{name}' has {joint.nv} velocities; only 1-DOF joints can be actuated")
        actuated_v.append(joint.idx_v)
        actuated_q.append(joint.idx_q)
    if len(set(actuated_v)) != len(actuated_v):
        raise ParameterError(f"an actuated joint is listed twice in {list(spec.actuated)}")
    actuated_v = np.array(actuated_v, dtype=int)
    return mechanism_class(
        model=model,
        visual_model=visual_model,
        closures=spec.closures,
        frame_pairs=tuple(pairs),
        constraint_models=pin.StdVec_RigidConstraintModel(cmodels),
        actuated=spec.actuated,
        actuated_v=actuated_v,
        actuated_q=np.array(actuated_q, dtype=int),
        passive_v=np.setdiff1d(np.arange(model.nv), actuated_v),
        urdf=urdf,
        **extra,
    )


def load_mechanism(
    urdf: str | Path,
    closures: str | Path,
    *,
    package_dirs: list[str] | None = None,
    visuals: bool = True,
    parameters: dict[str, float] | None = None,
) -> Mechanism:
    """Load a mechanism from a URDF file and a closures file (TOML or Gepetto's robot.yaml).

    Args:
        urdf: path to the URDF of the spanning tree.
        closures: path to the closures TOML, or to a ``robot.yaml``.
        package_dirs: folders to resolve ``package://`` meshes in (default:
            the URDF's folder and its parent).
        visuals: load the visuals; False needs no meshes.
        parameters: the URDF is a template: the value of each ``${name}`` placeholder
            (see ``_template``; a Template's ``placeholders()`` gives them).

    Raises:
        ParameterError: a file is missing or malformed, or a name is unknown.
    """
    urdf = Path(urdf)
    try:
        text = urdf.read_text()
    except OSError as error:
        raise ParameterError(f"cannot read URDF {urdf}: {error.strerror or error}") from None
    if parameters is not None:
        text = render_template(text, parameters, source=str(urdf))
    if package_dirs is None:
        package_dirs = [str(urdf.resolve().parent), str(urdf.resolve().parent.parent)]
    return build_mechanism(text, ClosureSpec.from_file(closures), package_dirs=package_dirs, visuals=visuals)
