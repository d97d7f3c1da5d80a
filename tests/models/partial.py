"""Test mechanisms closed by partial closures, each also written the classical ways.

The same physical mechanism is cut in different places:
- ``four_bar_three_ways``: the planar four-bar of mechanisms.py closed at its
  coupler pin by a 3D point (as there), by a ``hinge``, and with the pin's
  revolute in the tree (on a massless link) and a 6D weld;
- ``rssr_three_ways``: a spatial RSSR cut at the rocker's base revolute
  (``hinge`` to the ground), with that revolute in the tree and a weld, or
  the classical way, its rocker on the ground and a 3D point at the rod's end;
- ``distance_delta``: the delta of mechanisms.py with its twelve ball joints
  and six rods replaced by six ``distance`` closures, the platform on a
  floating joint; ``ball_delta_massless`` is the ball-jointed one with the
  rods' mass set to zero, the same physics.
The closures file of each is written here, with the ``axis`` and
``distance`` keys that tree.py's writer does not know.
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np

from . import mechanisms
from .tree import Body, TreeMechanism, rod

PIN_AXIS = mechanisms.Y_DOWN


def write(tree: TreeMechanism, folder: Path, options: dict[str, dict] | None = None, *, ground: dict | None = None,
          floating: tuple[str, ...] = ()) -> tuple[Path, Path]:  # fmt: skip
    """Write ``tree``'s URDF and closures TOML, with extra keys per closure name and extra ground frames.

    Args:
        tree: the mechanism.
        folder: where to write.
        options: closure name -> extra TOML keys (axis, distance).
        ground: frame name -> position [m] of frames fixed to the world.
        floating: joints (written as balls) to make URDF floating joints.
    """
    urdf, closures = tree.write(folder)
    text = urdf.read_text()
    for name, xyz in (ground or {}).items():
        text = text.replace(
            '  <link name="world"/>',
            f'  <link name="world"/>\n  <link name="{name}"/>\n  <joint name="{name}_fix" type="fixed"><parent link="world"/>'
            f'<child link="{name}"/><origin xyz="{" ".join(repr(float(x)) for x in xyz)}" rpy="0 0 0"/></joint>',
        )
    for joint in floating:
        text = text.replace(f'<joint name="{joint}" type="continuous">', f'<joint name="{joint}" type="floating">')
    urdf.write_text(text)
    toml = closures.read_text()
    for joint in floating:
        toml = toml.replace(f'{joint} = "spherical"\n', "")
    for name, extra in (options or {}).items():
        keys = "".join(f"{key} = {_toml(value)}\n" for key, value in extra.items())
        toml = toml.replace(f'name = "{name}"\n', f'name = "{name}"\n{keys}')
    closures.write_text(toml)
    return urdf, closures


def _toml(value) -> str:
    if isinstance(value, (tuple, list)):
        return "[" + ", ".join(repr(float(x)) for x in value) + "]"
    return repr(float(value))


# --- The planar four-bar, closed three ways at its coupler pin ------------------------


def four_bar_three_ways(folder: Path) -> dict[str, tuple[Path, Path]]:
    """{"point", "hinge", "weld"} -> (urdf, closures) of the same four-bar."""
    point = mechanisms.four_bar()
    hinge = copy.deepcopy(point)
    hinge.name, hinge.closures = "four_bar_hinge", [("pin_C", "hinge", "coupler_tip", "rocker_tip")]
    weld = copy.deepcopy(point)
    weld.name = "four_bar_weld"
    rocker = next(b for b in weld.bodies if b.name == "rocker")
    weld.bodies.append(Body("pin_link", "rocker", "pin_joint", "revolute", rocker.sites["rocker_tip"], PIN_AXIS, mass=0.0,
                            inertia=np.zeros((3, 3)), sites={"pin_frame": (0.0, 0.0, 0.0)}))  # fmt: skip
    weld.closures = [("pin_C", "6d", "coupler_tip", "pin_frame")]
    return {
        "point": write(point, folder / "point"),
        "hinge": write(hinge, folder / "hinge", {"pin_C": {"axis": PIN_AXIS}}),
        "weld": write(weld, folder / "weld"),
    }


# --- A spatial RSSR, cut at its rocker's base revolute -------------------------------

RADIUS = 0.01
RSSR = {"crank_tip": (0.1, 0.0, 0.0), "rocker_base": (0.3, 0.2, 0.0), "rocker_tip": (0.3, 0.2, 0.25)}


def rssr_three_ways(folder: Path) -> dict[str, tuple[Path, Path]]:
    """{"point", "hinge", "weld"} -> (urdf, closures) of the same RSSR (crank about Y, rocker about X).

    In the hinge and weld forms the rocker hangs from the rod's lower end on a
    ball joint, and its base frame is held on the ground's revolute axis.
    """
    crank_tip, base, tip = (np.array(RSSR[k]) for k in ("crank_tip", "rocker_base", "rocker_tip"))
    crank = rod("crank", "world", "crank", "revolute", (0, 0, 0), crank_tip, 0.3, axis=(0, 1, 0))
    rod_ = rod("rod", "crank", "rod_ball", "ball", crank_tip, tip - crank_tip, 0.1, radius=RADIUS, sites={"rod_end": tuple(tip - crank_tip)})
    classic = rod("rocker", "world", "rocker", "revolute", base, tip - base, 0.4, axis=(1, 0, 0), sites={"rocker_tip": (0, 0, 0.25)})
    hanging = rod("rocker", "rod", "rocker_ball", "ball", tip - crank_tip, base - tip, 0.4, sites={"rocker_base": tuple(base - tip)})
    pin_link = Body("pin_link", "world", "rocker_pin", "revolute", tuple(base), (1, 0, 0), mass=0.0, inertia=np.zeros((3, 3)),
                    sites={"pin_frame": (0.0, 0.0, 0.0)})  # fmt: skip
    point = TreeMechanism("rssr_point", [crank, rod_, classic], [("rocker_pin", "3d", "rod_end", "rocker_tip")], ["crank"])
    hinge = TreeMechanism("rssr_hinge", [crank, rod_, hanging], [("rocker_pin", "hinge", "ground_D", "rocker_base")], ["crank"])
    weld = TreeMechanism("rssr_weld", [crank, rod_, pin_link, hanging], [("rocker_pin", "6d", "pin_frame", "rocker_base")], ["crank"])
    return {
        "point": write(point, folder / "point"),
        "hinge": write(hinge, folder / "hinge", {"rocker_pin": {"axis": (1.0, 0.0, 0.0)}}, ground={"ground_D": base}),
        "weld": write(weld, folder / "weld"),
    }


# --- The delta, with its rods as distance closures -----------------------------------


def ball_delta_massless() -> TreeMechanism:
    """mechanisms.delta() with massless rods: the physics a delta of distance closures describes."""
    tree = mechanisms.delta()
    for body in tree.bodies:
        if body.name.startswith("rod"):
            body.mass, body.inertia = 0.0, np.zeros((3, 3))
    return tree


def distance_delta(folder: Path) -> tuple[Path, Path]:
    """The delta's arms and platform, the platform on a floating joint, six distance closures of the rod length."""
    ball = mechanisms.delta()
    p = mechanisms.DELTA
    arms = [b for b in ball.bodies if b.name.startswith("arm")]
    platform = copy.deepcopy(next(b for b in ball.bodies if b.name == "platform"))
    rods = {b.name: b for b in ball.bodies if b.name.startswith("rod")}
    origin = np.asarray(platform.origin) + np.asarray(rods["rod1a"].origin) + np.asarray(next(a for a in arms if a.name == "arm1").origin)
    platform.parent, platform.joint, platform.origin = "world", "platform_free", tuple(origin)
    platform.sites["platform_rod1a"] = (0.0, 0.0, 0.0)
    bodies = [copy.deepcopy(a) for a in arms]
    closures, options = [], {}
    for name, body in rods.items():
        arm = next(a for a in bodies if a.name == body.parent)
        arm.sites[f"{name}_elbow"] = body.origin
        closures.append((f"{name}_length", "distance", f"{name}_elbow", f"platform_{name}"))
        options[f"{name}_length"] = {"distance": p["rod"]}
    tree = TreeMechanism("delta_distance", [*bodies, platform], closures, list(ball.actuated))
    return write(tree, folder, options, floating=("platform_free",))
