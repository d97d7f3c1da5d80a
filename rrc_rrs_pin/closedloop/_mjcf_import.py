"""MJCF -> Mechanism: MuJoCo's bodies, joints and inertias as a Pinocchio tree, its equalities as closures.

Pinocchio 4.1's MJCF parser keeps only the first body under ``<worldbody>``
(a four-bar whose crank and rocker both hang from the world loses the
rocker, and the constraint parser then fails: see the README's notes), and
returns the newer constraint classes. So the file is compiled by MuJoCo
itself, which resolves defaults, orientations, ``fromto`` and inertias from
geoms, and the Pinocchio tree is built from the compiled ``MjModel``:

- each body's joints, in order, with their anchors (``jnt_pos``) and axes in
  the body frame: hinge -> revolute, slide -> prismatic, ball ->
  ``JointModelSpherical``, free -> ``JointModelFreeFlyer`` (a floating base);
  a body without joints is fixed to its parent (inertia merged, frames kept);
- the body inertia (``body_mass``, ``body_ipos``, ``body_iquat``, ``body_inertia``),
  the dofs' armature and damping, and the gravity;
- a frame per body and per site, named as in the file;
- each active (``eq_active0``) ``<connect>`` as a 3D closure and ``<weld>`` as a 6D one, with the anchors
  and relative pose of the compiled ``eq_data`` (MuJoCo's own reading of
  ``anchor``/``relpose``, which it completes at ``qpos0``); site-based ones
  close the two sites; ``solref``, ``solimp`` and ``torquescale`` shape
  MuJoCo's soft constraint and have no meaning for an exact closure;
- the actuated joints from ``<actuator>``, in order (joint transmissions only);
- the primitive geoms as the visual model.

Coordinates match MuJoCo's joint by joint (hinge/slide angles, ``ref``
included), except that quaternions are (x, y, z, w) in Pinocchio and
(w, x, y, z) in MuJoCo, and a free joint's linear velocity is in the body's
axes in Pinocchio, in the world's in MuJoCo: see :class:`MujocoCoordinates`.
"""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path

import numpy as np
import pinocchio as pin

from ._files import MAX_MODEL_BYTES, read_text_file
from ._errors import ParameterError, unknown_name_message
from ._mechanism import Mechanism, free_bases, mechanism_from_model
from ._spec import Closure, ClosureSpec

log = logging.getLogger(__name__)


def _mujoco():
    try:
        import mujoco
    except ImportError:
        raise ParameterError("reading an MJCF needs MuJoCo: pip install mujoco") from None
    return mujoco


def _se3(pos, quat_wxyz) -> pin.SE3:
    w, x, y, z = (float(c) for c in quat_wxyz)
    return pin.SE3(pin.Quaternion(w, x, y, z).normalized().matrix(), np.asarray(pos, dtype=float))


def _unit(axis) -> np.ndarray:
    a = np.asarray(axis, dtype=float)
    return a / np.linalg.norm(a)


def _joint_model(mujoco, kind: int, axis: np.ndarray):
    """The Pinocchio joint of a MuJoCo joint type, and its motion at a scalar value (for ``ref``)."""
    if kind == mujoco.mjtJoint.mjJNT_HINGE:
        return pin.JointModelRevoluteUnaligned(axis), lambda value: pin.SE3(pin.exp3(value * axis), np.zeros(3))
    if kind == mujoco.mjtJoint.mjJNT_SLIDE:
        return pin.JointModelPrismaticUnaligned(axis), lambda value: pin.SE3(np.eye(3), value * axis)
    if kind == mujoco.mjtJoint.mjJNT_BALL:
        return pin.JointModelSpherical(), None
    return pin.JointModelFreeFlyer(), None


@dataclasses.dataclass(frozen=True, eq=False)
class MujocoCoordinates:
    """The map between a Mechanism loaded from an MJCF and the MjModel of the same file.

    Attributes:
        model: the compiled MjModel.
        joints: per MuJoCo joint (pin idx_q, pin idx_v, MuJoCo qposadr,
            MuJoCo dofadr, MuJoCo type).
    """

    model: object
    joints: tuple[tuple[int, int, int, int, int], ...]

    def _copy(self, source: np.ndarray, out: np.ndarray, to_mujoco: bool) -> np.ndarray:
        mujoco = _mujoco()
        for iq, _, aq, _, kind in self.joints:
            (src, dst), turn = ((iq, aq), _wxyz) if to_mujoco else ((aq, iq), _xyzw)
            if kind == mujoco.mjtJoint.mjJNT_FREE:
                out[dst : dst + 3] = source[src : src + 3]
                out[dst + 3 : dst + 7] = turn(source[src + 3 : src + 7])
            elif kind == mujoco.mjtJoint.mjJNT_BALL:
                out[dst : dst + 4] = turn(source[src : src + 4])
            else:
                out[dst] = source[src]
        return out

    def qpos(self, q: np.ndarray) -> np.ndarray:
        """MuJoCo qpos of a Pinocchio configuration q."""
        return self._copy(np.asarray(q, dtype=float), np.array(self.model.qpos0, dtype=float), True)

    def q(self, qpos: np.ndarray) -> np.ndarray:
        """The Pinocchio configuration of a MuJoCo qpos (same size: a quaternion is 4 numbers in both)."""
        return self._copy(np.asarray(qpos, dtype=float), np.zeros(self.model.nq), False)

    def velocity_map(self, q: np.ndarray) -> np.ndarray:
        """T, shape (nv, nv), with qvel = T v: a free joint's linear velocity turns from body to world axes."""
        mujoco = _mujoco()
        T = np.zeros((self.model.nv, self.model.nv))
        for iq, iv, _, av, kind in self.joints:
            n = {mujoco.mjtJoint.mjJNT_FREE: 6, mujoco.mjtJoint.mjJNT_BALL: 3}.get(kind, 1)
            T[av : av + n, iv : iv + n] = np.eye(n)
            if kind == mujoco.mjtJoint.mjJNT_FREE:
                T[av : av + 3, iv : iv + 3] = pin.Quaternion(*q[iq + 3 : iq + 7][[3, 0, 1, 2]]).normalized().matrix()
        return T


def _wxyz(xyzw):
    return np.array([xyzw[3], xyzw[0], xyzw[1], xyzw[2]])


def _xyzw(wxyz):
    return np.array([wxyz[1], wxyz[2], wxyz[3], wxyz[0]])


def _check_equalities(mujoco, spec, source: str) -> None:
    """One line for an equality that names a missing body or site (before MuJoCo's own compile error)."""
    bodies = [b.name for b in spec.bodies if b.name]
    sites = [s.name for s in spec.sites if s.name]
    for k, eq in enumerate(spec.equalities):
        label = f"equality '{eq.name}'" if eq.name else f"equality #{k + 1}"
        if eq.type not in (mujoco.mjtEq.mjEQ_CONNECT, mujoco.mjtEq.mjEQ_WELD):
            raise ParameterError(f"{source}: {label} is a {mujoco.mjtEq(eq.type).name[5:].lower()} equality; only connect and weld close loops here")
        kind, valid = ("site", sites) if eq.objtype == mujoco.mjtObj.mjOBJ_SITE else ("body", bodies)
        for name in (eq.name1, eq.name2):
            if name and name not in valid:
                raise ParameterError(f"{source}: {label}: {unknown_name_message(kind, name, valid)}")


def _compile(path: Path):
    mujoco = _mujoco()
    source = str(path)
    read_text_file(path, "MJCF", MAX_MODEL_BYTES)  # a regular UTF-8 file of bounded size, before MuJoCo opens it
    try:
        spec = mujoco.MjSpec.from_file(source)
    except (ValueError, FileNotFoundError, OSError) as error:
        raise ParameterError(f"{source} is not a readable MJCF: {str(error).splitlines()[0] if str(error) else error}") from None
    _check_equalities(mujoco, spec, source)
    try:
        return mujoco, spec.compile()
    except ValueError as error:
        raise ParameterError(f"{source}: MuJoCo does not compile it: {str(error).splitlines()[0]}") from None


def _name(mujoco, m, kind, index: int, fallback: str) -> str:
    return mujoco.mj_id2name(m, kind, index) or fallback


def tree_from_mjmodel(m, source: str = "MJCF") -> tuple[pin.Model, MujocoCoordinates, dict[int, tuple[int, pin.SE3]]]:
    """The Pinocchio tree of a compiled MjModel (module docstring).

    Returns:
        The model, the coordinate map, and for each MuJoCo body id the
        Pinocchio joint it moves with and its frame's placement there.
    """
    mujoco = _mujoco()
    model = pin.Model()
    model.name = m.names[: m.names.index(b"\0")].decode() or "mjcf"
    attached = {0: (0, pin.SE3.Identity())}
    joints = []
    dof_data = []
    for b in range(1, m.nbody):
        name = _name(mujoco, m, mujoco.mjtObj.mjOBJ_BODY, b, f"body{b}")
        joint_id, parent_in_joint = attached[int(m.body_parentid[b])]
        # The body's frame in the frame of the joint it moves with: its rest pose until a joint of its own.
        body_in_joint = parent_in_joint * _se3(m.body_pos[b], m.body_quat[b])
        for j in range(int(m.body_jntadr[b]), int(m.body_jntadr[b]) + int(m.body_jntnum[b])):
            kind = int(m.jnt_type[j])
            jname = _name(mujoco, m, mujoco.mjtObj.mjOBJ_JOINT, j, f"{name}_joint{j}")
            joint, motion = _joint_model(mujoco, kind, _unit(m.jnt_axis[j]))
            if kind == mujoco.mjtJoint.mjJNT_FREE:
                if int(m.body_parentid[b]) != 0 or int(m.body_jntnum[b]) != 1:
                    raise ParameterError(f"{source}: free joint '{jname}' must be the only joint of a child of the world (body '{name}')")
                # MuJoCo's free joint places the body frame in the world: qpos0 is the body's pose, not a placement.
                placement, body_in_joint = pin.SE3.Identity(), pin.SE3.Identity()
            else:
                # MuJoCo turns the body about the joint's anchor (body axes), joint after joint, by (value - ref).
                anchor = pin.SE3(np.eye(3), np.asarray(m.jnt_pos[j], dtype=float))
                placement = body_in_joint * anchor
                ref = float(m.qpos0[m.jnt_qposadr[j]]) if motion is not None else 0.0
                body_in_joint = (motion(-ref) if ref else pin.SE3.Identity()) * anchor.inverse()
            joint_id = model.addJoint(joint_id, joint, placement, jname)
            model.addJointFrame(joint_id, -1)
            fresh = model.joints[joint_id]
            dof_data.append((fresh.idx_v, fresh.nv, int(m.jnt_dofadr[j])))
            joints.append((fresh.idx_q, fresh.idx_v, int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j]), kind))
        inertia_frame = _se3(m.body_ipos[b], m.body_iquat[b])
        R = inertia_frame.rotation
        inertia = pin.Inertia(float(m.body_mass[b]), inertia_frame.translation, R @ np.diag(m.body_inertia[b]) @ R.T)
        model.appendBodyToJoint(joint_id, inertia, body_in_joint)
        model.addBodyFrame(name, joint_id, body_in_joint, -1)
        attached[b] = (joint_id, body_in_joint)
    for s in range(m.nsite):
        joint_id, body_in_joint = attached[int(m.site_bodyid[s])]
        site = _name(mujoco, m, mujoco.mjtObj.mjOBJ_SITE, s, f"site{s}")
        model.addFrame(pin.Frame(site, joint_id, body_in_joint * _se3(m.site_pos[s], m.site_quat[s]), pin.FrameType.OP_FRAME), False)
    for attribute, values in (("armature", m.dof_armature), ("damping", m.dof_damping)):
        array = getattr(model, attribute)
        for iv, nv, av in dof_data:
            array[iv : iv + nv] = values[av : av + nv]
        setattr(model, attribute, array)
    model.gravity = pin.Motion(np.asarray(m.opt.gravity, dtype=float), np.zeros(3))
    return model, MujocoCoordinates(m, tuple(joints)), attached


def _closures(mujoco, m, model: pin.Model, attached: dict[int, tuple[int, pin.SE3]]) -> list[Closure]:
    """The active connect and weld equalities as closures, adding their anchor frames to ``model``."""
    closures = []
    for e in range(m.neq):
        if not m.eq_active0[e]:
            continue
        name = _name(mujoco, m, mujoco.mjtObj.mjOBJ_EQUALITY, e, f"equality{e}")
        kind = "3d" if m.eq_type[e] == mujoco.mjtEq.mjEQ_CONNECT else "6d"
        data = np.asarray(m.eq_data[e], dtype=float)
        if m.eq_objtype[e] == mujoco.mjtObj.mjOBJ_SITE:
            frames = [_name(mujoco, m, mujoco.mjtObj.mjOBJ_SITE, int(i), f"site{i}") for i in (m.eq_obj1id[e], m.eq_obj2id[e])]
        else:
            # connect: data[0:3] on body1, data[3:6] on body2; weld: data[3:6] on body1, data[0:3] on body2,
            # body2's orientation = body1's * quaternion data[6:10] (MuJoCo's engine_core_constraint.c).
            if kind == "3d":
                local = [pin.SE3(np.eye(3), data[0:3]), pin.SE3(np.eye(3), data[3:6])]
            else:
                local = [_se3(data[3:6], data[6:10]), pin.SE3(np.eye(3), data[0:3])]
            frames = []
            for side, (body, placement) in enumerate(zip((m.eq_obj1id[e], m.eq_obj2id[e]), local), start=1):
                joint_id, body_in_joint = attached[int(body)]
                frame = f"{name}_frame{side}"
                model.addFrame(pin.Frame(frame, joint_id, body_in_joint * placement, pin.FrameType.OP_FRAME), False)
                frames.append(frame)
        closures.append(Closure(name, kind, frames[0], frames[1]))
    return closures


def _visuals(mujoco, m, model: pin.Model, attached: dict[int, tuple[int, pin.SE3]]) -> pin.GeometryModel:
    """The geoms as a Pinocchio GeometryModel of primitive shapes, coloured by ``geom_rgba``.

    Planes and meshes are left out (a viewer draws the world's floor itself;
    mesh geoms need their files, which MuJoCo has already read into its own
    arrays): the count left out is logged.
    """
    import coal

    kinds = mujoco.mjtGeom
    shapes = {
        kinds.mjGEOM_SPHERE: lambda size: coal.Sphere(size[0]),
        kinds.mjGEOM_CAPSULE: lambda size: coal.Capsule(size[0], 2.0 * size[1]),  # both along the geom's z
        kinds.mjGEOM_CYLINDER: lambda size: coal.Cylinder(size[0], 2.0 * size[1]),
        kinds.mjGEOM_ELLIPSOID: lambda size: coal.Ellipsoid(*size),
        kinds.mjGEOM_BOX: lambda size: coal.Box(*(2.0 * np.asarray(size))),
    }
    visuals = pin.GeometryModel()
    skipped = 0
    for g in range(m.ngeom):
        shape = shapes.get(int(m.geom_type[g]))
        if shape is None:
            skipped += 1
            continue
        joint_id, body_in_joint = attached[int(m.geom_bodyid[g])]
        name = _name(mujoco, m, mujoco.mjtObj.mjOBJ_GEOM, g, f"geom{g}")
        placement = body_in_joint * _se3(m.geom_pos[g], m.geom_quat[g])
        geometry = pin.GeometryObject(name, joint_id, placement, shape(np.asarray(m.geom_size[g], dtype=float)))
        geometry.meshColor = np.asarray(m.geom_rgba[g], dtype=float)
        visuals.addGeometryObject(geometry)
    if skipped:
        log.info("%d plane or mesh geom(s) are not in the visual model", skipped)
    return visuals


def _actuated(mujoco, m, source: str) -> tuple[str, ...]:
    names = []
    for a in range(m.nu):
        label = _name(mujoco, m, mujoco.mjtObj.mjOBJ_ACTUATOR, a, f"actuator #{a + 1}")
        if m.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_JOINT:
            raise ParameterError(f"{source}: actuator '{label}' does not drive a joint; only joint transmissions are read")
        names.append(_name(mujoco, m, mujoco.mjtObj.mjOBJ_JOINT, int(m.actuator_trnid[a, 0]), ""))
    if not names:
        raise ParameterError(f"{source}: no <actuator> drives a joint; name the actuated joints with <motor joint=...>")
    return tuple(names)


@dataclasses.dataclass(frozen=True, eq=False)
class MjcfMechanism(Mechanism):
    """A Mechanism loaded from an MJCF, with the map to MuJoCo's coordinates of the same file.

    Attributes:
        mujoco_coordinates: see :class:`MujocoCoordinates`; its ``model`` is the compiled MjModel.
    """

    mujoco_coordinates: MujocoCoordinates | None = None


def load_mjcf(path: str | Path, *, visuals: bool = True) -> MjcfMechanism:
    """Load a closed-loop mechanism from one MJCF file (module docstring).

    A top-level body on a free joint that no equality ties to the rest is
    the floating base. With ``visuals``, the primitive geoms (spheres,
    capsules, cylinders, ellipsoids, boxes) are the visual model.

    Raises:
        ParameterError: an unreadable file, an equality naming a missing body
            or site, an equality other than connect/weld, an actuator that
            drives no joint, or a free joint below the top level.
    """
    path = Path(path)
    mujoco, m = _compile(path)
    model, coordinates, attached = tree_from_mjmodel(m, str(path))
    closures = _closures(mujoco, m, model, attached)
    spec = ClosureSpec(tuple(closures), _actuated(mujoco, m, str(path)))
    return mechanism_from_model(
        model, spec, visual_model=_visuals(mujoco, m, model, attached) if visuals else None,
        floating=bool(free_bases(model, closures)), mjcf=read_text_file(path, "MJCF", MAX_MODEL_BYTES),
        mechanism_class=MjcfMechanism, mujoco_coordinates=coordinates,
    )  # fmt: skip
