"""URDF of the 2-RRC/1-RRS manipulator's spanning tree, generated from its parameters.

URDF has no spherical or cylindrical joint, so the closed mechanism is cut
into a tree (see the README, "Model"):

- leg 2 carries the platform: hip R(X), knee R(X), then the cylinder joint
  written as a slider P(X) followed by a roll R(X), then the platform as a
  fixed child;
- leg 1 is hip R(-Y), knee R(-Y), ending in the tip frame ``leg1_tip`` at P1;
  the spherical joint is the 3D point closure ``leg1_tip`` = ``platform_P1``;
- leg 3 is hip R(X), knee R(X), slider P(X), roll R(X), ending in the sleeve
  ``leg3_sleeve``; it is welded (6D closure) to ``platform_P3``.

With these axes the joint angles follow the paper's signs: hip = theta_i,
knee = alpha_i - theta_i, slider = x_p, roll = gamma - alpha_i.

The platform's welded to leg 3's sleeve, so the two are one rigid body. Its
spatial inertia is split evenly between the ``platform`` and ``leg3_sleeve``
bodies of the tree: any split gives the same constrained dynamics, and an
even one keeps the tree's mass matrix non-singular (a massless sleeve would
give leg 3's slider and roll no inertia, and ``constraintDynamics`` NaN).
"""

from __future__ import annotations

import math
from xml.etree import ElementTree as ET

from .parameters import Parameters

PLATFORM_MASS_SHARE_ON_LEG3 = 0.5
"""Fraction of the platform's spatial inertia carried by leg 3's sleeve body."""

# Visual dimensions [m]: only the look of the model, never its dynamics.
_JOINT_RADIUS = 0.012
_JOINT_LENGTH = 0.03
_SHAFT_RADIUS = 0.006
_SHAFT_HALF_LENGTH = 0.12
_PLATFORM_THICKNESS = 0.012
_BALL_RADIUS = 0.015

_COLOURS = {
    "base": (0.35, 0.37, 0.40, 1.0),
    "leg1": (0.85, 0.33, 0.10, 1.0),
    "leg2": (0.00, 0.45, 0.74, 1.0),
    "leg3": (0.47, 0.67, 0.19, 1.0),
    "joint": (0.15, 0.15, 0.15, 1.0),
    "platform": (0.93, 0.69, 0.13, 0.9),
}


def _fmt(*values: float) -> str:
    return " ".join(repr(float(v)) for v in values)


class _Writer:
    """Builds the URDF element tree; one method per URDF element kind."""

    def __init__(self, name: str):
        self.robot = ET.Element("robot", name=name)
        for colour, rgba in _COLOURS.items():
            material = ET.SubElement(self.robot, "material", name=colour)
            ET.SubElement(material, "color", rgba=_fmt(*rgba))

    def link(self, name: str) -> ET.Element:
        return ET.SubElement(self.robot, "link", name=name)

    @staticmethod
    def inertial(link: ET.Element, mass: float, com, inertia) -> None:
        """Add an inertial at ``com`` [m] with diagonal ``inertia`` (ixx, iyy, izz) [kg m^2]."""
        inertial = ET.SubElement(link, "inertial")
        ET.SubElement(inertial, "origin", xyz=_fmt(*com), rpy="0 0 0")
        ET.SubElement(inertial, "mass", value=repr(float(mass)))
        ixx, iyy, izz = inertia
        ET.SubElement(inertial, "inertia", ixx=repr(ixx), ixy="0.0", ixz="0.0", iyy=repr(iyy), iyz="0.0", izz=repr(izz))

    @staticmethod
    def visual(link: ET.Element, name: str, shape: str, size, xyz, rpy=(0.0, 0.0, 0.0), colour="joint") -> None:
        visual = ET.SubElement(link, "visual", name=name)
        ET.SubElement(visual, "origin", xyz=_fmt(*xyz), rpy=_fmt(*rpy))
        geometry = ET.SubElement(visual, "geometry")
        if shape == "box":
            ET.SubElement(geometry, "box", size=_fmt(*size))
        elif shape == "cylinder":
            ET.SubElement(geometry, "cylinder", radius=repr(float(size[0])), length=repr(float(size[1])))
        else:
            ET.SubElement(geometry, "sphere", radius=repr(float(size[0])))
        ET.SubElement(visual, "material", name=colour)

    def joint(self, name: str, kind: str, parent: str, child: str, xyz, axis=None, limit=None) -> None:
        joint = ET.SubElement(self.robot, "joint", name=name, type=kind)
        ET.SubElement(joint, "origin", xyz=_fmt(*xyz), rpy="0 0 0")
        ET.SubElement(joint, "parent", link=parent)
        ET.SubElement(joint, "child", link=child)
        if axis is not None:
            ET.SubElement(joint, "axis", xyz=_fmt(*axis))
        if limit is not None:
            ET.SubElement(joint, "limit", lower=repr(-limit), upper=repr(limit), effort="1000.0", velocity="100.0")


# Rotations that lay a URDF cylinder (axis along its local Z) along X or Y.
_ALONG_X = (0.0, math.pi / 2, 0.0)
_ALONG_Y = (math.pi / 2, 0.0, 0.0)
_REVOLUTE_LIMIT = 2 * math.pi  # [rad] wide: every working mode must fit
_SLIDER_LIMIT = 1.0  # [m]


def _bar_inertia(params: Parameters, leg: int, link: int) -> tuple[float, float, float]:
    """(ixx, iyy, izz) of a link: the paper's J about both transverse axes, the section's about the bar's own axis."""
    mass = params.link_mass(leg, link)
    axial = mass * (params.link_width**2 + params.link_depth**2) / 12.0
    transverse = params.link_inertia(leg, link)
    return (axial, transverse, transverse) if leg == 1 else (transverse, axial, transverse)


def generate_urdf(params: Parameters) -> str:
    """Return the URDF text of the mechanism's spanning tree for ``params``.

    The output is deterministic, so the committed ``urdf/rrc_rrs.urdf`` can be
    compared with it byte for byte.
    """
    w = _Writer("rrc_rrs")
    width, depth = params.link_width, params.link_depth

    base = w.link("base")
    w.visual(base, "base_plate", "box", (params.b1 + 0.16, 2 * params.b2 + 0.12, 0.01), ((params.b1 - 0.04) / 2, 0.0, -0.012), colour="base")
    for name, xyz, rpy in (
        ("base_B1", (params.b1, 0.0, 0.0), _ALONG_Y),
        ("base_B2", (0.0, params.b2, 0.0), _ALONG_X),
        ("base_B3", (0.0, -params.b2, 0.0), _ALONG_X),
    ):
        w.visual(base, name, "cylinder", (_JOINT_RADIUS, _JOINT_LENGTH), xyz, rpy)

    def leg(number: int, origin, axis, along) -> str:
        """Hip and knee of one leg; return the name of its distal link."""
        bar_rpy, joint_rpy = (((0.0, 0.0, 0.0), _ALONG_Y) if number == 1 else ((0.0, 0.0, math.pi / 2), _ALONG_X))
        parent, xyz = "base", origin
        for link, role in ((1, "hip"), (2, "knee")):
            length = params.link_length(number, link)
            name = f"leg{number}_link{link}"
            body = w.link(name)
            w.inertial(body, params.link_mass(number, link), [along[k] * length / 2 for k in range(3)], _bar_inertia(params, number, link))
            w.visual(body, f"{name}_bar", "box", (length, depth, width), [along[k] * length / 2 for k in range(3)], bar_rpy, colour=f"leg{number}")
            if link == 2:
                w.visual(body, f"leg{number}_knee_pin", "cylinder", (_JOINT_RADIUS * 0.8, _JOINT_LENGTH), (0.0, 0.0, 0.0), joint_rpy)
            w.joint(f"leg{number}_{role}", "revolute", parent, name, xyz, axis, _REVOLUTE_LIMIT)
            parent, xyz = name, [along[k] * length for k in range(3)]
        return parent

    # Leg 1, R-R-S in the OXZ plane: axes along -Y make the angles positive from +X toward +Z.
    tip_parent = leg(1, (params.b1, 0.0, 0.0), (0.0, -1.0, 0.0), (1.0, 0.0, 0.0))
    tip = w.link("leg1_tip")
    w.visual(tip, "leg1_ball", "sphere", (_BALL_RADIUS,), (0.0, 0.0, 0.0))
    w.joint("leg1_tip_mount", "fixed", tip_parent, "leg1_tip", (params.l12, 0.0, 0.0))

    # Legs 2 and 3, R-R-C in the OYZ plane: angles positive from +Y toward +Z.
    m0_leg3 = PLATFORM_MASS_SHARE_ON_LEG3 * params.m0
    platform_rotational = (params.Jx, params.Jy, params.Jz)
    for number, y in ((2, params.b2), (3, -params.b2)):
        distal = leg(number, (0.0, y, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0))
        length = params.link_length(number, 2)
        slider = w.link(f"leg{number}_slider")
        w.joint(f"leg{number}_slide", "prismatic", distal, slider.get("name"), (0.0, length, 0.0), (1.0, 0.0, 0.0), _SLIDER_LIMIT)
        sleeve = w.link(f"leg{number}_sleeve")
        w.visual(sleeve, f"leg{number}_sleeve_collar", "cylinder", (_SHAFT_RADIUS * 2.2, 0.04), (0.0, 0.0, 0.0), _ALONG_X, colour=f"leg{number}")
        if number == 3:
            # The sleeve frame lies on the cylinder line y = -b4 of the platform, so P is at +b4 in it.
            share = PLATFORM_MASS_SHARE_ON_LEG3
            w.inertial(sleeve, m0_leg3, (0.0, params.b4, 0.0), [share * j for j in platform_rotational])
        w.joint(f"leg{number}_roll", "revolute", slider.get("name"), sleeve.get("name"), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0), _REVOLUTE_LIMIT)

    platform = w.link("platform")
    share = 1.0 - PLATFORM_MASS_SHARE_ON_LEG3
    w.inertial(platform, params.m0 - m0_leg3, (0.0, 0.0, 0.0), [share * j for j in platform_rotational])
    plate_x0, plate_x1 = -0.06, params.b3
    w.visual(platform, "platform_plate", "box", (plate_x1 - plate_x0, 2 * params.b4, _PLATFORM_THICKNESS), ((plate_x0 + plate_x1) / 2, 0.0, 0.0), colour="platform")
    for side, y in (("P2", params.b4), ("P3", -params.b4)):
        w.visual(platform, f"platform_shaft_{side}", "cylinder", (_SHAFT_RADIUS, 2 * _SHAFT_HALF_LENGTH), (0.0, y, 0.0), _ALONG_X)
    w.joint("platform_mount", "fixed", "leg2_sleeve", "platform", (0.0, -params.b4, 0.0))
    for name, xyz in (("platform_P1", (params.b3, 0.0, 0.0)), ("platform_P3", (0.0, -params.b4, 0.0))):
        w.link(name)
        w.joint(f"{name}_mount", "fixed", "platform", name, xyz)

    ET.indent(w.robot)
    header = "<?xml version=\"1.0\"?>\n<!-- Generated by scripts/generate_urdf.py from rrc_rrs_pin.rrc_rrs.parameters; do not edit. -->\n"
    return header + ET.tostring(w.robot, encoding="unicode") + "\n"
