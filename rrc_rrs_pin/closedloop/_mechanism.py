"""URDF + closures file -> Mechanism: the Pinocchio tree, its closures and its actuation.

Every joint and frame named in the closures file is looked up once, here;
the rest of the layer works with the ids and index arrays this builds.
The URDF's root link is the world, or (``root="free_flyer"``) a floating
base on a free-flyer joint; an MJCF goes through ``_mjcf_import``.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
import pinocchio as pin

from ._errors import ParameterError, unknown_name_message
from ._spec import Closure, ClosureSpec


class MechanismData(pin.Data):
    """A mechanism's scratch space: Pinocchio's Data for its tree, plus one constraint data per closure.

    It is to a :class:`Mechanism` what ``pin.Data`` is to ``pin.Model``:
    every function that computes writes here, never into the mechanism.
    It is a ``pin.Data``, so every Pinocchio algorithm takes it.

    Attributes:
        mechanism: the mechanism it belongs to.
        constraint_datas: one ``RigidConstraintData`` per closure (the
            closures' placements oMc1, oMc2 after a kinematics pass).
        closure_items: (closure, constraint model, constraint data) of each
            closure as a Python tuple: iterating Pinocchio's StdVec
            containers from Python costs about 20 us a pass (pin 4.1).
    """

    def __init__(self, mechanism: "Mechanism"):
        super().__init__(mechanism.model)
        self.mechanism = mechanism
        self.constraint_datas = mechanism.create_constraint_datas()
        self.closure_items = tuple(zip(mechanism.closures, list(mechanism.constraint_models), list(self.constraint_datas)))


@dataclasses.dataclass(frozen=True, eq=False)
class Mechanism:
    """A closed-loop mechanism: a Pinocchio tree, its closures and its actuated joints.

    Attributes:
        model: the spanning tree (fixed base).
        visual_model: the URDF visuals for a viewer, or None if loaded without them.
        closures: the loop closures, in the order of the constraint rows.
        frame_pairs: (frame1_id, frame2_id) of each closure.
        constraint_models: the closures as Pinocchio RigidConstraintModels in
            LOCAL axes (frame1's), for lcaba, constraintDynamics and the Jacobian;
            a partial closure's (6D, or 3D for a distance) gives only its placements.
        actuated: the actuated joint names, in the order of tau.
        actuated_v: their velocity indices, shape (na,).
        actuated_q: their configuration indices, shape (na,).
        passive_v: the other velocity indices, shape (nv - na,).
        urdf: the URDF text of the tree ("" when it came from an MJCF).
        mjcf: the MJCF text it came from, or "".
        base_joint: the free-flyer joint of a floating base, or None (fixed base).

    A Mechanism never changes after it is built (Pinocchio's Model); every
    scratch array lives in the :class:`MechanismData` that ``create_data``
    returns (Pinocchio's Data, plus the closures' constraint datas). Keep one
    data per thread; results never depend on what was computed before.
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
    mjcf: str = ""
    base_joint: str | None = None

    @property
    def constraint_rows(self) -> int:
        """Total closure rows m."""
        return sum(c.rows for c in self.closures)

    @property
    def base_v(self) -> np.ndarray:
        """Velocity indices of the floating base's free-flyer, shape (6,), or (0,) for a fixed base."""
        if self.base_joint is None:
            return np.zeros(0, dtype=int)
        joint = self.model.joints[self.model.getJointId(self.base_joint)]
        return np.arange(joint.idx_v, joint.idx_v + joint.nv)

    @property
    def partial_closures(self) -> bool:
        """True when a closure is a hinge, cylinder, planar or distance: lcaba cannot take it."""
        return any(c.partial for c in self.closures)

    @property
    def attached_to_world(self) -> bool:
        """True when a closure has an end on the universe (joint 0)."""
        return any(cm.joint1_id == 0 or cm.joint2_id == 0 for cm in self.constraint_models)

    def create_data(self) -> MechanismData:
        """Fresh scratch space for this mechanism: a Pinocchio Data with the closures' constraint datas."""
        return MechanismData(self)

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


_PER_CONFIGURATION = ("lowerPositionLimit", "upperPositionLimit", "positionLimitMargin")
"""Per-configuration joint data that a rewrite carries over for the joints it keeps."""

_PER_VELOCITY = (
    "lowerVelocityLimit", "upperVelocityLimit", "lowerEffortLimit", "upperEffortLimit", "armature", "damping",
    "friction", "rotorInertia", "rotorGearRatio", "lowerDryFrictionLimit", "upperDryFrictionLimit",
)  # fmt: skip
"""Per-velocity joint data that a rewrite carries over for the joints it keeps (pin 4.1 names:
``velocityLimit`` and ``effortLimit`` are the upper limits)."""

_UNIT = {"x": np.array([1.0, 0.0, 0.0]), "y": np.array([0.0, 1.0, 0.0]), "z": np.array([0.0, 0.0, 1.0])}


def _joint_for(kind: str) -> pin.JointModel:
    """The Pinocchio joint of a rewrite: a ball, or a universal joint about a then the turned b."""
    if kind == "spherical":
        return pin.JointModelSpherical()
    return pin.JointModelUniversal(_UNIT[kind[-2]], _UNIT[kind[-1]])


def _rewrite_joints(model: pin.Model, kinds: dict[str, str]) -> pin.Model:
    """A copy of ``model`` whose joints named in ``kinds`` become balls or universal joints.

    The joints keep their ids, placements and bodies, and the frames are
    copied in order, so frame ids and the visual model stay valid. The kept
    joints keep their limits and dynamic data; the new ones get the bounds
    pin 4.1's URDF parser writes for an unlimited joint (lower velocity bound
    = upper, lower effort bound = -upper): addJoint leaves both lower bounds
    at +max, which buildReducedModel then refuses against copied upper bounds.
    """
    new = pin.Model()
    new.name = model.name
    for jid in range(1, model.njoints):
        name = model.names[jid]
        joint = _joint_for(kinds[name]) if name in kinds else model.joints[jid]
        new_id = new.addJoint(model.parents[jid], joint, model.jointPlacements[jid], name)
        new.appendBodyToJoint(new_id, model.inertias[jid], pin.SE3.Identity())
        old, fresh = model.joints[jid], new.joints[new_id]
        q_new, v_new = slice(fresh.idx_q, fresh.idx_q + fresh.nq), slice(fresh.idx_v, fresh.idx_v + fresh.nv)
        if name in kinds:
            for lower, upper, sign in (("lowerVelocityLimit", "upperVelocityLimit", 1.0), ("lowerEffortLimit", "upperEffortLimit", -1.0)):
                bound = getattr(new, lower)
                bound[v_new] = sign * getattr(new, upper)[v_new]
                setattr(new, lower, bound)
            continue
        q_old, v_old = slice(old.idx_q, old.idx_q + old.nq), slice(old.idx_v, old.idx_v + old.nv)
        for names, fresh_slice, old_slice in ((_PER_CONFIGURATION, q_new, q_old), (_PER_VELOCITY, v_new, v_old)):
            for attribute in names:
                if hasattr(model, attribute):  # names of pin 4.1; older wheels lack some
                    values = getattr(new, attribute)
                    values[fresh_slice] = getattr(model, attribute)[old_slice]
                    setattr(new, attribute, values)
    for frame in list(model.frames)[1:]:
        new.addFrame(pin.Frame(frame), False)
    new.gravity = model.gravity
    return new


def _apply_rewrites(model: pin.Model, visual_model, rewrites: tuple[tuple[str, str], ...]):
    for name, _ in rewrites:
        joint_id(model, name)
    rebuilt = {name: kind for name, kind in rewrites if kind != "fixed"}
    if rebuilt:
        model = _rewrite_joints(model, rebuilt)
    fixed = [joint_id(model, name) for name, kind in rewrites if kind == "fixed"]
    if fixed:
        reference = pin.neutral(model)
        if visual_model is None:
            model = pin.buildReducedModel(model, fixed, reference)
        else:
            model, visual_model = pin.buildReducedModel(model, visual_model, fixed, reference)
    return model, visual_model


ROOTS = ("fixed", "free_flyer")
"""How the tree's root link meets the world: welded, or a free-flying base (pin.JointModelFreeFlyer)."""

FREE_FLYER = "JointModelFreeFlyer"


def _parse_urdf(urdf: str, root: str | None) -> pin.Model:
    """The URDF's tree, its root link welded or on a free-flyer named ``root_joint``."""
    try:
        if root == "free_flyer":
            return pin.buildModelFromXML(urdf, pin.JointModelFreeFlyer())
        return pin.buildModelFromXML(urdf)
    except (RuntimeError, ValueError) as error:
        raise ParameterError(f"the URDF does not parse: {error}") from None


def build_mechanism(
    urdf: str,
    spec: ClosureSpec,
    *,
    package_dirs: list[str] | None = None,
    visuals: bool = True,
    root: str | None = None,
    mechanism_class: type[Mechanism] = Mechanism,
    **extra,
) -> Mechanism:
    """Build a Mechanism from URDF text and a closure spec.

    Args:
        urdf: the URDF text of the spanning tree.
        spec: the closures, actuated joints and joint rewrites.
        package_dirs: folders to resolve ``package://`` meshes in.
        visuals: load the URDF visuals (meshes must then be found).
        root: None or "fixed" welds the URDF's root link to the world;
            "free_flyer" puts it on a free-flyer joint, the floating base
            (a URDF whose root link is already "world" with one floating
            joint below keeps that joint as the base instead).
        mechanism_class: a Mechanism subclass to build, for a specialisation.
        **extra: its extra fields.

    Raises:
        ParameterError: when a frame or joint named in ``spec`` is missing, an
            actuated joint is not one-dimensional, a mesh cannot be found, or
            a floating joint would make a free-flying base that ``root`` does not declare.
    """
    if root not in (None, *ROOTS):
        raise ParameterError(f"root {root!r} is not one of {', '.join(ROOTS)}")
    model = _parse_urdf(urdf, None)
    if root == "free_flyer" and not free_bases(model, spec.closures):
        model = _parse_urdf(urdf, root)
    visual_model = None
    if visuals:
        try:
            visual_model = pin.buildGeomFromUrdfString(model, urdf, pin.GeometryType.VISUAL, package_dirs=package_dirs or [])
        except ValueError as error:
            raise ParameterError(f"{error} (pass package_dirs=[...] to find meshes, or visuals=False)") from None
    model, visual_model = _apply_rewrites(model, visual_model, spec.joint_types)
    return mechanism_from_model(model, spec, visual_model=visual_model, floating=root == "free_flyer", urdf=urdf,
                                mechanism_class=mechanism_class, **extra)  # fmt: skip


def _constraint_models(model: pin.Model, closures) -> tuple[list[tuple[int, int]], list[pin.RigidConstraintModel]]:
    pairs, cmodels = [], []
    for closure in closures:
        f1, f2 = frame_id(model, closure.frame1), frame_id(model, closure.frame2)
        frame1, frame2 = model.frames[f1], model.frames[f2]
        if frame1.parentJoint == frame2.parentJoint:
            raise ParameterError(f"closure '{closure.name}' joins two frames of the same body; it closes no loop")
        # A partial closure's constraint model gives only its placements (see _partial).
        kind = pin.ContactType.CONTACT_3D if closure.kind in ("3d", "distance") else pin.ContactType.CONTACT_6D
        cm = pin.RigidConstraintModel(
            kind, model, frame1.parentJoint, frame1.placement, frame2.parentJoint, frame2.placement, pin.ReferenceFrame.LOCAL
        )
        cm.name = closure.name
        pairs.append((f1, f2))
        cmodels.append(cm)
    return pairs, cmodels


def _joint_pairs(model: pin.Model, closures) -> list[tuple[int, int]]:
    """The parent joints of each closure's two frames."""
    return [(model.frames[frame_id(model, c.frame1)].parentJoint, model.frames[frame_id(model, c.frame2)].parentJoint) for c in closures]


def free_bases(model: pin.Model, closures) -> list[int]:
    """Joint ids of the free-flyers that none of ``closures`` ties to the rest: the floating bases."""
    return _untied_free_flyers(model, _joint_pairs(model, closures))


def _untied_free_flyers(model: pin.Model, joint_pairs: list[tuple[int, int]]) -> list[int]:
    """Free-flyer joints whose subtree no closure ties to the rest: free-flying bases, not closed-loop bodies.

    A delta's platform on a free-flyer, held by rods to the arms, is tied; a
    robot's floating base, whose loops all close inside its own subtree, is not.
    """
    out = []
    for jid in range(1, model.njoints):
        if model.joints[jid].shortname() != FREE_FLYER:
            continue
        subtree = set(model.subtrees[jid])
        tied = any((j1 in subtree) != (j2 in subtree) for j1, j2 in joint_pairs)
        if not tied:
            out.append(jid)
    return out


def mechanism_from_model(
    model: pin.Model,
    spec: ClosureSpec,
    *,
    visual_model: pin.GeometryModel | None = None,
    floating: bool = False,
    urdf: str = "",
    mjcf: str = "",
    mechanism_class: type[Mechanism] = Mechanism,
    **extra,
) -> Mechanism:
    """A Mechanism from a Pinocchio tree whose frames carry the closures of ``spec`` (joint rewrites done).

    Args:
        model: the tree.
        spec: its closures and actuated joints (``spec.joint_types`` is not read).
        visual_model: its visuals, or None.
        floating: the tree has a free-flying base (one free-flyer joint that
            no closure ties to the rest); False refuses such a joint.
        urdf, mjcf: the text it came from, if any.
        mechanism_class: a Mechanism subclass to build.
        **extra: its extra fields.

    Raises:
        ParameterError: on unknown names, an actuated joint that is not 1-DOF,
            or a free-flyer joint that ``floating`` does not match.
    """
    pairs, cmodels = _constraint_models(model, spec.closures)
    free = _untied_free_flyers(model, [(cm.joint1_id, cm.joint2_id) for cm in cmodels])
    names = ", ".join(f"'{model.names[j]}'" for j in free)
    if free and not floating:
        raise ParameterError(
            f"joint {names} is a free-flyer that no closure ties to the rest: a floating base, whose 6 motions would pass "
            "for internal modes; load with root='free_flyer' to treat it as the base"
        )
    if floating and len(free) != 1:
        raise ParameterError(f"a floating base needs exactly one free-flyer joint that no closure ties to the rest; found {len(free)} ({names or 'none'})")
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
        mjcf=mjcf,
        base_joint=model.names[free[0]] if floating else None,
        **extra,
    )
