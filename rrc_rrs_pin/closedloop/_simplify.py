"""Model simplification: three concurrent revolutes through massless links become one spherical joint.

URDF has no ball joint, so a ball is often written as three revolutes whose
axes meet at one point, joined by massless links. Those three angles are a
chart of SO(3) with a gimbal lock: where two axes align, the joint rates
needed for a smooth motion diverge (on a Cassie-like leg they reach
thousands of rad/s) and any integrator slows to a crawl or fails. A
``pin.JointModelSpherical`` (a quaternion) has no such point.

:func:`revolute_balls` finds such triples (j1 -> j2 -> j3, each the only
child of the one before, the bodies of j1 and j2 massless, the three axes
concurrent and independent at the neutral configuration).
:func:`merge_revolute_balls` rebuilds a Mechanism with each of them as one
spherical joint named after j1, at the axes' common point, carrying the
body of j3 (and the massless ones, for completeness); every other joint,
every frame and every closure keeps its name and its place, so closures
and frame ids stay valid. Frames on the massless links are carried by the
merged joint. ``load_mechanism(..., merge_ball_joints=True)`` applies it;
the default keeps the user's joints one for one, and a simulation then
watches each triple's gimbal lock (see ``_events``).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin

from ._mechanism import Mechanism

MASSLESS = 1e-9
"""A link is massless when its mass [kg] and the largest entry of its inertia [kg m^2] are below this."""

CONCURRENCY_TOLERANCE = 1e-9
"""Largest distance of an axis from the three axes' common point [m]."""

INDEPENDENCE_TOLERANCE = 1e-6
"""Smallest singular value of the three unit axes, at the neutral configuration, for a ball [-]."""

_REVOLUTE_AXES = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0), "JointModelRZ": (0.0, 0.0, 1.0)}

_PER_VELOCITY = (
    "effortLimit", "velocityLimit", "armature", "damping", "friction", "rotorInertia", "rotorGearRatio",
    "lowerDryFrictionLimit", "upperDryFrictionLimit",
)  # fmt: skip


@dataclasses.dataclass(frozen=True)
class RevoluteBall:
    """Three revolutes that act as one ball joint.

    Attributes:
        joints: the three joint ids, parent first.
        names: their names.
        axes: their unit axes in their own joint frames, shape (3, 3).
        centre: the axes' common point in j1's frame at the neutral configuration [m].
        offsets: jiMj at the neutral configuration of j1, j2, j3 relative to the
            merged joint's frame (at the centre, axes of j1).
    """

    joints: tuple[int, int, int]
    names: tuple[str, str, str]
    axes: np.ndarray
    centre: np.ndarray
    offsets: tuple[pin.SE3, pin.SE3, pin.SE3]


def _revolute_axis(joint) -> np.ndarray | None:
    name = joint.shortname()
    if name in _REVOLUTE_AXES:
        return np.array(_REVOLUTE_AXES[name])
    if name == "JointModelRevoluteUnaligned":
        axis = np.array(joint.extract().axis, dtype=float)
        return axis / np.linalg.norm(axis)
    return None


def _massless(inertia: pin.Inertia) -> bool:
    return inertia.mass <= MASSLESS and float(np.abs(inertia.inertia).max()) <= MASSLESS


def _common_point(points: list[np.ndarray], axes: list[np.ndarray]) -> tuple[np.ndarray, float]:
    """The point nearest the three lines (least squares) and its largest distance from them."""
    projectors = [np.eye(3) - np.outer(a, a) for a in axes]
    A = np.vstack(projectors)
    b = np.concatenate([P @ p for P, p in zip(projectors, points)])
    c = np.linalg.lstsq(A, b, rcond=None)[0]
    return c, max(float(np.linalg.norm(P @ (c - p))) for P, p in zip(projectors, points))


def revolute_balls(model: pin.Model, keep: set[str] = frozenset()) -> list[RevoluteBall]:
    """Every triple of revolutes in ``model`` that forms a ball (module docstring), none with a joint in ``keep``."""
    children = [[] for _ in range(model.njoints)]
    for jid in range(1, model.njoints):
        children[model.parents[jid]].append(jid)
    found, used = [], set()
    for j1 in range(1, model.njoints):
        chain = [j1]
        while len(chain) < 3 and len(children[chain[-1]]) == 1:
            chain.append(children[chain[-1]][0])
        if len(chain) < 3 or used & set(chain) or any(model.names[j] in keep for j in chain):
            continue
        axes_local = [_revolute_axis(model.joints[j]) for j in chain]
        if any(a is None for a in axes_local) or not (_massless(model.inertias[chain[0]]) and _massless(model.inertias[chain[1]])):
            continue
        M12 = model.jointPlacements[chain[1]]
        M13 = M12 * model.jointPlacements[chain[2]]
        placements = [pin.SE3.Identity(), M12, M13]
        axes = [M.rotation @ a for M, a in zip(placements, axes_local)]
        centre, distance = _common_point([M.translation for M in placements], axes)
        if distance > CONCURRENCY_TOLERANCE or np.linalg.svd(np.array(axes), compute_uv=False)[-1] < INDEPENDENCE_TOLERANCE:
            continue
        frame = pin.SE3(np.eye(3), centre)  # the merged joint's frame in j1's
        offsets = tuple(frame.actInv(M) for M in placements)
        found.append(RevoluteBall(tuple(chain), tuple(model.names[j] for j in chain), np.array(axes_local), centre, offsets))
        used |= set(chain)
    return found


def _copy_joint_data(model: pin.Model, new: pin.Model, kept: list[tuple[int, int]]) -> None:
    """Limits and per-velocity data of the kept joints (old id, new id), in one indexed copy per array."""
    spans = {"q": ([], []), "v": ([], [])}
    for old_id, new_id in kept:
        old, fresh = model.joints[old_id], new.joints[new_id]
        spans["q"][0].extend(range(old.idx_q, old.idx_q + old.nq))
        spans["q"][1].extend(range(fresh.idx_q, fresh.idx_q + fresh.nq))
        spans["v"][0].extend(range(old.idx_v, old.idx_v + old.nv))
        spans["v"][1].extend(range(fresh.idx_v, fresh.idx_v + fresh.nv))
    arrays = [("q", name) for name in ("lowerPositionLimit", "upperPositionLimit")]
    arrays += [("v", name) for name in _PER_VELOCITY if hasattr(model, name)]  # names of pin 4.1; older wheels lack some
    for space, name in arrays:
        values = np.array(getattr(new, name), dtype=float)
        values[spans[space][1]] = np.asarray(getattr(model, name))[spans[space][0]]
        setattr(new, name, values)


def _merged_model(model: pin.Model, balls: list[RevoluteBall]) -> tuple[pin.Model, dict[int, tuple[int, pin.SE3]]]:
    """The model with each ball merged, and old joint id -> (new joint id, new joint frame M old joint frame at neutral)."""
    head = {ball.joints[0]: ball for ball in balls}
    inner = {j: (ball, k) for ball in balls for k, j in enumerate(ball.joints) if k}
    new = pin.Model()
    new.name = model.name
    where: dict[int, tuple[int, pin.SE3]] = {0: (0, pin.SE3.Identity())}
    kept: list[tuple[int, int]] = []
    for jid in range(1, model.njoints):
        if jid in inner:
            ball, k = inner[jid]
            where[jid] = (where[ball.joints[0]][0], ball.offsets[k])
            new.appendBodyToJoint(where[jid][0], ball.offsets[k].act(model.inertias[jid]), pin.SE3.Identity())
            continue
        parent, parent_offset = where[model.parents[jid]]
        if jid in head:
            ball = head[jid]
            placement = parent_offset * model.jointPlacements[jid] * pin.SE3(np.eye(3), ball.centre)
            new_id = new.addJoint(parent, pin.JointModelSpherical(), placement, model.names[jid])
            where[jid] = (new_id, ball.offsets[0])
        else:
            new_id = new.addJoint(parent, model.joints[jid], parent_offset * model.jointPlacements[jid], model.names[jid])
            kept.append((jid, new_id))
            where[jid] = (new_id, pin.SE3.Identity())
        new.appendBodyToJoint(new_id, where[jid][1].act(model.inertias[jid]), pin.SE3.Identity())
    for frame in list(model.frames)[1:]:
        joint, offset = where[frame.parentJoint]
        frame_type = pin.FrameType.OP_FRAME if frame.type == pin.FrameType.JOINT and frame.parentJoint in inner else frame.type
        new.addFrame(pin.Frame(frame.name, joint, frame.parentFrame, offset * frame.placement, frame_type), False)
    _copy_joint_data(model, new, kept)
    new.gravity = model.gravity
    return new, where


def merge_revolute_balls(mech: Mechanism) -> Mechanism:
    """``mech`` with every three-revolute ball as one ``pin.JointModelSpherical`` (module docstring).

    Actuated joints are never merged. Joint, frame and closure names are kept.
    """
    balls = revolute_balls(mech.model, keep=set(mech.actuated))
    if not balls:
        return mech
    model, where = _merged_model(mech.model, balls)
    cmodels = []
    for cm in mech.constraint_models:
        (j1, o1), (j2, o2) = where[cm.joint1_id], where[cm.joint2_id]
        copy = pin.RigidConstraintModel(cm.type, model, j1, o1 * cm.joint1_placement, j2, o2 * cm.joint2_placement, cm.reference_frame)
        copy.name = cm.name
        cmodels.append(copy)
    visual_model = None
    if mech.visual_model is not None:
        visual_model = pin.GeometryModel()
        for geometry in mech.visual_model.geometryObjects:
            moved = geometry.copy()
            joint, offset = where[geometry.parentJoint]
            moved.parentJoint, moved.placement = joint, offset * geometry.placement
            visual_model.addGeometryObject(moved)
    joints = [model.joints[model.getJointId(name)] for name in mech.actuated]
    actuated_v = np.array([j.idx_v for j in joints], dtype=int)
    return dataclasses.replace(
        mech,
        model=model,
        visual_model=visual_model,
        constraint_models=pin.StdVec_RigidConstraintModel(cmodels),
        actuated_v=actuated_v,
        actuated_q=np.array([j.idx_q for j in joints], dtype=int),
        passive_v=np.setdiff1d(np.arange(model.nv), actuated_v),
    )


def gimbal_measures(mech: Mechanism) -> dict[str, callable]:
    """For each unmerged three-revolute ball: q -> (smallest singular value of its three world axes, its joints).

    The axes are unit vectors, orthogonal for a well-posed chart: the value
    is 1 there and 0 at gimbal lock.
    """
    model, data = mech.model, mech.create_data()
    measures = {}
    for ball in revolute_balls(model, keep=set(mech.actuated)):

        def measure(q, ball=ball):
            pin.forwardKinematics(model, data, q)
            axes = np.array([data.oMi[j].rotation @ a for j, a in zip(ball.joints, ball.axes)])
            return float(np.linalg.svd(axes, compute_uv=False)[-1]), ball.names

        measures[f"gimbal {ball.names[0]}"] = measure
    return measures
