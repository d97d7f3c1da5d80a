"""A tiny description of a closed-loop test mechanism, written out as URDF + closures file and as MJCF.

One in-code description feeds both files, so Pinocchio (through the URDF) and
MuJoCo (through the MJCF) see the same bodies, joints and closure points.
Every body frame is world-aligned in the neutral configuration and sits at
its joint, which keeps the two formats' conventions out of the way: a
joint's origin is a plain offset in its parent's frame.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

GRAVITY = 9.81  # [m/s^2], along -Z: Pinocchio's default, written into the MJCF too


@dataclasses.dataclass
class Body:
    """A rigid body and the joint that carries it.

    Attributes:
        name: the body (URDF link, MJCF body) name.
        parent: the parent body's name, or "world".
        joint: the joint's name.
        kind: "revolute", "prismatic" or "ball" (a URDF continuous joint,
            rewritten to a Pinocchio spherical joint by the closures file).
        origin: the joint's position in the parent's frame [m].
        axis: the joint axis (revolute, prismatic), unit.
        mass: [kg].
        com: centre of mass in the body frame [m].
        inertia: 3x3 inertia about the centre of mass, body axes [kg m^2].
        sites: closure points, name -> position in the body frame [m].
    """

    name: str
    parent: str
    joint: str
    kind: str
    origin: tuple[float, float, float]
    axis: tuple[float, float, float] = (1.0, 0.0, 0.0)
    mass: float = 1.0
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)
    inertia: np.ndarray = dataclasses.field(default_factory=lambda: 1e-3 * np.eye(3))
    sites: dict[str, tuple[float, float, float]] = dataclasses.field(default_factory=dict)


def rod(name: str, parent: str, joint: str, kind: str, origin, tip, mass: float, *, axis=(1.0, 0.0, 0.0), radius: float = 0.01, sites=None) -> Body:
    """A uniform rod from its joint to ``tip`` (body frame): bar inertia plus a thin axial term."""
    tip = np.asarray(tip, dtype=float)
    length = float(np.linalg.norm(tip))
    d = tip / length
    transverse, axial = mass * length**2 / 12.0, 0.5 * mass * radius**2
    inertia = transverse * (np.eye(3) - np.outer(d, d)) + axial * np.outer(d, d)
    return Body(name, parent, joint, kind, tuple(origin), tuple(axis), mass, tuple(0.5 * tip), inertia, dict(sites or {}))


@dataclasses.dataclass
class TreeMechanism:
    """A test mechanism: bodies, closures, actuated joints.

    Attributes:
        name: the robot name.
        bodies: parents before children.
        closures: (name, kind, site1, site2), kind "3d" or "6d".
        actuated: the actuated joints' names.
    """

    name: str
    bodies: list[Body]
    closures: list[tuple[str, str, str, str]]
    actuated: list[str]

    @property
    def balls(self) -> list[str]:
        return [b.joint for b in self.bodies if b.kind == "ball"]

    # --- URDF + closures --------------------------------------------------

    def urdf(self) -> str:
        f = _fmt
        lines = [f'<robot name="{self.name}">', '  <link name="world"/>']
        for b in self.bodies:
            I = b.inertia
            lines += [
                f'  <link name="{b.name}"><inertial><origin xyz="{f(b.com)}" rpy="0 0 0"/><mass value="{float(b.mass)!r}"/>'
                f'<inertia ixx="{float(I[0, 0])!r}" ixy="{float(I[0, 1])!r}" ixz="{float(I[0, 2])!r}" iyy="{float(I[1, 1])!r}" iyz="{float(I[1, 2])!r}" izz="{float(I[2, 2])!r}"/>'
                "</inertial></link>",
            ]
            kind = {"revolute": "revolute", "prismatic": "prismatic", "ball": "continuous"}[b.kind]
            limit = '<limit lower="-10" upper="10" effort="100" velocity="100"/>' if kind != "continuous" else ""
            lines.append(
                f'  <joint name="{b.joint}" type="{kind}"><parent link="{b.parent}"/><child link="{b.name}"/>'
                f'<origin xyz="{f(b.origin)}" rpy="0 0 0"/><axis xyz="{f(b.axis)}"/>{limit}</joint>'
            )
            for site, xyz in b.sites.items():
                lines += [
                    f'  <link name="{site}"/>',
                    f'  <joint name="{site}_fix" type="fixed"><parent link="{b.name}"/><child link="{site}"/>'
                    f'<origin xyz="{f(xyz)}" rpy="0 0 0"/></joint>',
                ]
        lines.append("</robot>")
        return "\n".join(lines) + "\n"

    def closures_toml(self) -> str:
        out = [f"actuated = [{', '.join(repr(a) for a in self.actuated)}]".replace("'", '"'), ""]
        for name, kind, s1, s2 in self.closures:
            out += ["[[closure]]", f'name = "{name}"', f'kind = "{kind}"', f'frame1 = "{s1}"', f'frame2 = "{s2}"', ""]
        if self.balls:
            out.append("[joint_types]")
            out += [f'{joint} = "spherical"' for joint in self.balls]
        return "\n".join(out) + "\n"

    def robot_yaml(self) -> str:
        """The closures in Gepetto's robot.yaml format (kinds upper-case, as its files write them)."""
        pairs = ", ".join(f"[{s1}, {s2}]" for _, _, s1, s2 in self.closures)
        kinds = ", ".join(kind.upper() for _, kind, _, _ in self.closures)
        lines = [f"closed_loop: [{pairs}]", f"type: [{kinds}]", f"name_mot: [{', '.join(self.actuated)}]"]
        if self.balls:
            lines += [f"joint_name: [{', '.join(self.balls)}]", f"joint_type: [{', '.join('SPHERICAL' for _ in self.balls)}]"]
        return "\n".join(lines) + "\n"

    def write(self, folder: Path, *, yaml: bool = False) -> tuple[Path, Path]:
        """Write ``<name>.urdf`` and its closures file (TOML, or robot.yaml) into ``folder``."""
        folder.mkdir(parents=True, exist_ok=True)
        urdf = folder / f"{self.name}.urdf"
        urdf.write_text(self.urdf())
        closures = folder / ("robot.yaml" if yaml else f"{self.name}.closures.toml")
        closures.write_text(self.robot_yaml() if yaml else self.closures_toml())
        return urdf, closures

    # --- MJCF -------------------------------------------------------------

    def mjcf(self) -> str:
        """The same tree for MuJoCo: no geoms (so no contacts), closure points as sites."""
        f = _fmt
        children: dict[str, list[Body]] = {}
        for b in self.bodies:
            children.setdefault(b.parent, []).append(b)

        def body(b: Body, depth: int) -> list[str]:
            pad = "  " * depth
            I = b.inertia
            out = [f'{pad}<body name="{b.name}" pos="{f(b.origin)}">']
            if b.kind == "ball":
                out.append(f'{pad}  <joint name="{b.joint}" type="ball"/>')
            else:
                kind = "hinge" if b.kind == "revolute" else "slide"
                out.append(f'{pad}  <joint name="{b.joint}" type="{kind}" axis="{f(b.axis)}"/>')
            full = f"{float(I[0, 0])!r} {float(I[1, 1])!r} {float(I[2, 2])!r} {float(I[0, 1])!r} {float(I[0, 2])!r} {float(I[1, 2])!r}"
            out.append(f'{pad}  <inertial pos="{f(b.com)}" mass="{float(b.mass)!r}" fullinertia="{full}"/>')
            out += [f'{pad}  <site name="{s}" pos="{f(xyz)}"/>' for s, xyz in b.sites.items()]
            for child in children.get(b.name, []):
                out += body(child, depth + 1)
            out.append(f"{pad}</body>")
            return out

        lines = [
            f'<mujoco model="{self.name}">',
            '  <compiler angle="radian" inertiafromgeom="false"/>',
            f'  <option gravity="0 0 {-GRAVITY!r}"><flag contact="disable"/></option>',
            "  <worldbody>",
        ]
        for b in children.get("world", []):
            lines += body(b, 2)
        lines += ["  </worldbody>", "</mujoco>"]
        return "\n".join(lines) + "\n"


def _fmt(xyz) -> str:
    return " ".join(repr(float(x)) for x in xyz)
