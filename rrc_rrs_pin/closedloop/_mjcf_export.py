"""A MuJoCo twin of any loaded mechanism: its tree as MJCF bodies and joints, its closures as equality constraints.

The MJCF is written from the Pinocchio model itself, joint for joint: one
MJCF body per joint, placed by the joint's placement in its parent
(``model.jointPlacements``), carrying the joint at its origin with the same
axis, and the body's mass, centre of mass and inertia (``model.inertias``).
MuJoCo's mass matrix in its own coordinates is then Pinocchio's ``crba``,
and its ``qfrc_bias`` is ``rnea(q, v, 0)``. Each closure's two frames become
sites, and the closure an ``<equality>``: a ``connect`` for a 3d closure (a
ball joint), a ``weld`` for a 6d one.

Joints: revolute (bounded or not, any axis) -> ``hinge``, prismatic ->
``slide``, spherical -> ``ball``, universal -> two ``hinge`` joints of one
body (the second named ``<joint>_2``). Two departures, neither changes M or the bias:

- MuJoCo rejects a moving body without mass, which a URDF needs between
  two joints at one point (a cylinder's slider and its roll joint). Such a
  body is merged into its only child: MuJoCo lets one body carry several
  joints, applied in order like a chain, with the later joints' anchors and
  axes in the merged body's frame.
- MuJoCo also rejects inertias that break the triangle inequality
  (A + B >= C for the principal moments). Such a body is refused, naming it;
  ``inertias`` overrides it with one the caller knows to be equivalent for
  the motion (see tests/oracles/mjcf.py for the 2-RRC/1-RRS's platform).

No geoms (so no contacts); joint armature is carried over, damping and
friction are not (they enter neither crba nor rnea). Actuators: one
``general`` per actuated joint, force = ctrl - kp q - kd q_dot, so that
ctrl = tau_ff + kp q_d + kd q_dot_d applies a feed-forward-plus-PD law, and
kp = kd = 0 gives plain torque motors.

The state maps between the two: MuJoCo orders its joints as the bodies are
written (depth-first, children in Pinocchio's order), a ball's quaternion is
(w, x, y, z) where Pinocchio's is (x, y, z, w), and an unbounded revolute's
(cos, sin) pair is one MuJoCo angle. :class:`MjcfTwin` holds the MJCF text and
these maps; this module does not import mujoco.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from xml.etree import ElementTree as ET

import numpy as np
import pinocchio as pin

from ._errors import ParameterError, unknown_name_message
from ._mechanism import Mechanism

TIMESTEP = 1e-3
"""Default MJCF time step [s]."""

MASSLESS = 1e-12
"""A body lighter than this is massless for MuJoCo [kg] (its mjMINVAL is 1e-15; URDF massless links are exactly 0)."""

TRIANGLE_TOLERANCE = 1e-12
"""Relative slack of the triangle inequality on principal moments, for rounding [-]."""

_FIXED_AXIS = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}
_KINDS = {
    "JointModelRX": ("hinge", "X"), "JointModelRY": ("hinge", "Y"), "JointModelRZ": ("hinge", "Z"),
    "JointModelRevoluteUnaligned": ("hinge", None),
    "JointModelRUBX": ("hinge", "X"), "JointModelRUBY": ("hinge", "Y"), "JointModelRUBZ": ("hinge", "Z"),
    "JointModelRevoluteUnboundedUnaligned": ("hinge", None),
    "JointModelPX": ("slide", "X"), "JointModelPY": ("slide", "Y"), "JointModelPZ": ("slide", "Z"),
    "JointModelPrismaticUnaligned": ("slide", None),
    "JointModelSpherical": ("ball", None),
    "JointModelUniversal": ("hinge", None),
}  # fmt: skip
"""Pinocchio joint -> (MJCF joint type, fixed axis or None for the joint's own axis or axes)."""

_UNBOUNDED = {"JointModelRUBX", "JointModelRUBY", "JointModelRUBZ", "JointModelRevoluteUnboundedUnaligned"}


@dataclasses.dataclass(frozen=True)
class MjcfTwin:
    """The MJCF of a mechanism and the maps between Pinocchio's and MuJoCo's state.

    Attributes:
        xml: the MJCF text.
        joints: the Pinocchio joint names in MuJoCo's joint order.
        qpos_index, dof_index: for each of ``joints``, its first qpos and dof address in MuJoCo.
        sites: the closure frames' names, which are the MJCF site names.
    """

    xml: str
    joints: tuple[str, ...]
    qpos_index: tuple[int, ...]
    dof_index: tuple[int, ...]
    sites: tuple[str, ...]
    _model: pin.Model = dataclasses.field(repr=False)

    def _pairs(self):
        model = self._model
        for name, qadr, vadr in zip(self.joints, self.qpos_index, self.dof_index):
            yield model.joints[model.getJointId(name)], qadr, vadr

    @property
    def nq(self) -> int:
        """MuJoCo's qpos size."""
        return sum(1 if j.shortname() in _UNBOUNDED else j.nq for j, _, _ in self._pairs())

    def qpos(self, q: np.ndarray) -> np.ndarray:
        """MuJoCo's qpos of Pinocchio's q, shape (nq_mj,)."""
        out = np.zeros(self.nq)
        for joint, qadr, _ in self._pairs():
            x = q[joint.idx_q : joint.idx_q + joint.nq]
            if joint.shortname() == "JointModelSpherical":
                out[qadr : qadr + 4] = (x[3], x[0], x[1], x[2])  # (x, y, z, w) -> (w, x, y, z)
            elif joint.shortname() in _UNBOUNDED:
                out[qadr] = np.arctan2(x[1], x[0])  # (cos, sin) -> angle
            else:
                out[qadr : qadr + joint.nq] = x  # one value per hinge or slide (a universal joint is two hinges)
        return out

    def qvel(self, v: np.ndarray) -> np.ndarray:
        """MuJoCo's qvel (or any dof vector) of Pinocchio's v, shape (nv,)."""
        out = np.zeros(len(v))
        for joint, _, vadr in self._pairs():
            out[vadr : vadr + joint.nv] = v[joint.idx_v : joint.idx_v + joint.nv]
        return out

    def to_pinocchio_v(self, x: np.ndarray) -> np.ndarray:
        """Pinocchio's velocity order of a MuJoCo dof vector (qvel, qfrc_bias, qacc), shape (nv,)."""
        out = np.zeros(len(x))
        for joint, _, vadr in self._pairs():
            out[joint.idx_v : joint.idx_v + joint.nv] = x[vadr : vadr + joint.nv]
        return out

    def to_pinocchio_matrix(self, M: np.ndarray) -> np.ndarray:
        """A MuJoCo dof-by-dof matrix (mj_fullM) in Pinocchio's velocity order, shape (nv, nv)."""
        order = self.to_pinocchio_v(np.arange(len(M), dtype=float)).astype(int)
        return M[np.ix_(order, order)]


def _fmt(*values: float) -> str:
    return " ".join(repr(float(v)) for v in values)


def _quat(rotation: np.ndarray) -> str:
    """MJCF quat (w, x, y, z) of a rotation matrix."""
    x, y, z, w = pin.Quaternion(rotation).coeffs()
    return _fmt(w, x, y, z)


def _joint_kind(model: pin.Model, jid: int) -> tuple[str, list]:
    """(MJCF joint type, the axis of each MJCF joint it becomes: [None] for a ball)."""
    joint = model.joints[jid]
    kind = _KINDS.get(joint.shortname())
    if kind is None:
        raise ParameterError(
            f"joint '{model.names[jid]}' is a {joint.shortname()}, which the MJCF export does not write "
            f"(it writes {', '.join(sorted(_KINDS))}; only a fixed base is supported)"
        )
    mj_type, fixed = kind
    if mj_type == "ball":
        return mj_type, [None]
    if fixed:
        return mj_type, [_FIXED_AXIS[fixed]]
    shape = joint.extract()
    # A universal joint turns about axis1, then about axis2 in the turned frame: two hinges of one body, in order.
    return mj_type, [shape.axis1, shape.axis2] if joint.shortname() == "JointModelUniversal" else [shape.axis]


def _check_inertia(name: str, inertia: pin.Inertia) -> None:
    moments = np.linalg.eigvalsh(inertia.inertia)
    if moments[0] + moments[1] < moments[2] * (1.0 - TRIANGLE_TOLERANCE):
        raise ParameterError(
            f"the body of joint '{name}' has principal moments {np.round(moments, 6).tolist()} kg m^2, which break the "
            f"triangle inequality ({moments[0]:.6g} + {moments[1]:.6g} < {moments[2]:.6g}) that MuJoCo requires; pass "
            f"inertias={{'{name}': pin.Inertia(...)}} with a valid inertia that is equivalent for this motion"
        )


def mjcf_twin(
    mech: Mechanism,
    *,
    timestep: float = TIMESTEP,
    kp: float = 0.0,
    kd: float = 0.0,
    inertias: Mapping[str, pin.Inertia] | None = None,
    name: str | None = None,
) -> MjcfTwin:
    """The MJCF of a loaded mechanism, closures included, and its state maps (module docstring).

    Args:
        mech: the mechanism (fixed base).
        timestep: MuJoCo's step [s].
        kp, kd: the actuators' PD gains [N m/rad or N/m], [N m s/rad or N s/m].
        inertias: per joint name, an inertia (about the joint frame, as
            ``model.inertias``) to write instead of the model's.
        name: the MJCF model name (default: the Pinocchio model's).

    Raises:
        ParameterError: on a non-positive step, negative gains, a joint type
            or closure kind with no MJCF counterpart, an unknown joint in
            ``inertias``, a massless body that cannot be merged, or an
            inertia MuJoCo would reject.
    """
    if not timestep > 0:
        raise ParameterError(f"MJCF timestep must be > 0 s, got {timestep!r}")
    if not (kp >= 0 and kd >= 0):
        raise ParameterError(f"actuator gains must be >= 0, got kp={kp!r}, kd={kd!r}")
    model = mech.model
    overrides = dict(inertias or {})
    for joint in overrides:
        if not model.existJointName(joint):
            raise ParameterError(unknown_name_message("joint in inertias", joint, list(model.names)[1:]))
    children: dict[int, list[int]] = {}
    for jid in range(1, model.njoints):
        children.setdefault(model.parents[jid], []).append(jid)
    sites: dict[int, list[tuple[str, pin.SE3]]] = {}
    for fid in dict.fromkeys(fid for pair in mech.frame_pairs for fid in pair):  # a frame may close two loops
        frame = model.frames[fid]
        sites.setdefault(frame.parentJoint, []).append((frame.name, frame.placement))
    body_names = {}
    for frame in model.frames:
        if frame.type == pin.FrameType.BODY and frame.parentJoint not in body_names and frame.placement.isIdentity():
            body_names[frame.parentJoint] = frame.name

    root = ET.Element("mujoco", model=name or model.name or "mechanism")
    ET.SubElement(root, "compiler", angle="radian", inertiafromgeom="false", autolimits="true")
    ET.SubElement(root, "option", timestep=repr(float(timestep)), gravity=_fmt(*model.gravity.linear), integrator="Euler")
    world = ET.SubElement(root, "worldbody")
    order: list[str] = []
    qpos_index: list[int] = []
    dof_index: list[int] = []
    counts = [0, 0]

    def add_sites(element, jid: int, offset: pin.SE3) -> None:
        for site, placement in sites.get(jid, ()):
            placed = offset * placement
            ET.SubElement(element, "site", name=site, pos=_fmt(*placed.translation), quat=_quat(placed.rotation))

    def add_joint(element, jid: int, offset: pin.SE3) -> None:
        mj_type, axes = _joint_kind(model, jid)
        joint = model.joints[jid]
        armature = model.armature[joint.idx_v : joint.idx_v + joint.nv]
        if armature.any() and mj_type == "ball" and not np.all(armature == armature[0]):
            raise ParameterError(f"ball joint '{model.names[jid]}' has unequal armature {armature.tolist()}; MuJoCo takes one per joint")
        order.append(model.names[jid])
        qpos_index.append(counts[0])
        dof_index.append(counts[1])
        for k, axis in enumerate(axes):
            attributes = {"name": model.names[jid] + (f"_{k + 1}" if k else ""), "type": mj_type}
            if axis is not None:
                attributes["axis"] = _fmt(*(offset.rotation @ np.asarray(axis, dtype=float)))
            if offset.translation.any():
                attributes["pos"] = _fmt(*offset.translation)
            if armature[k]:
                attributes["armature"] = repr(float(armature[k]))
            ET.SubElement(element, "joint", attributes)
        counts[0] += 4 if mj_type == "ball" else len(axes)
        counts[1] += joint.nv

    def add_body(parent_element, jid: int, parent_offset: pin.SE3) -> None:
        # parent_offset: the parent joint's frame in its MJCF body's (not the identity when bodies were merged).
        placement = parent_offset * model.jointPlacements[jid]
        element = ET.SubElement(parent_element, "body", pos=_fmt(*placement.translation), quat=_quat(placement.rotation))
        offset = pin.SE3.Identity()  # the current joint's frame in the MJCF body's
        while True:
            add_joint(element, jid, offset)
            add_sites(element, jid, offset)
            inertia = overrides.get(model.names[jid], model.inertias[jid])
            if inertia.mass > MASSLESS:
                break
            below = children.get(jid, [])
            if len(below) != 1:
                raise ParameterError(
                    f"the body of joint '{model.names[jid]}' has no mass and {len(below)} child joints: MuJoCo rejects "
                    "massless moving bodies, and only one with a single child joint can be merged into it; give it a mass"
                )
            jid = below[0]
            offset = offset * model.jointPlacements[jid]
        element.set("name", body_names.get(jid, model.names[jid] + "_body"))
        _check_inertia(model.names[jid], inertia)
        rotated = offset.rotation @ inertia.inertia @ offset.rotation.T
        ET.SubElement(
            element, "inertial", pos=_fmt(*(offset * inertia.lever)), mass=repr(float(inertia.mass)),
            fullinertia=_fmt(rotated[0, 0], rotated[1, 1], rotated[2, 2], rotated[0, 1], rotated[0, 2], rotated[1, 2]),
        )  # fmt: skip
        for child in children.get(jid, []):
            add_body(element, child, offset)

    add_sites(world, 0, pin.SE3.Identity())
    for jid in children.get(0, []):
        add_body(world, jid, pin.SE3.Identity())

    equality = ET.SubElement(root, "equality")
    for closure, (f1, f2) in zip(mech.closures, mech.frame_pairs):
        kinds = {"3d": "connect", "6d": "weld"}
        if closure.kind not in kinds:
            raise ParameterError(
                f"closure '{closure.name}' is of kind '{closure.kind}', which has no MuJoCo equality in this export (3d -> connect, 6d -> weld)"
            )
        ET.SubElement(equality, kinds[closure.kind], name=closure.name, site1=model.frames[f1].name, site2=model.frames[f2].name)
    actuator = ET.SubElement(root, "actuator")
    for joint in mech.actuated:
        ET.SubElement(
            actuator, "general", name=f"{joint}_motor", joint=joint, gainprm="1", biastype="affine", biasprm=_fmt(0.0, -kp, -kd)
        )
    ET.indent(root)
    xml = "<!-- Generated by rrc_rrs_pin.closedloop.mjcf_twin from the Pinocchio model; do not edit. -->\n"
    xml += ET.tostring(root, encoding="unicode") + "\n"
    site_names = tuple(name for joint_sites in sites.values() for name, _ in joint_sites)
    return MjcfTwin(xml, tuple(order), tuple(qpos_index), tuple(dof_index), site_names, model)
