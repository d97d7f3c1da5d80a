"""Closed-loop MJCF test models: the trees of mechanisms.py with MuJoCo's own equalities and actuators.

- ``four_bar``: crank and rocker both hang from ``<worldbody>`` (two top-level
  bodies, which Pinocchio 4.1's MJCF parser cannot read), closed by a
  site-based ``<connect>``; the reference pose is not assembled;
- ``delta``: three top-level arms, five ball-jointed rods closed on the
  platform by body-based ``<connect>`` with anchors (one by sites);
- ``weld_leg``: the leg with its ankle rods cut in the middle, each half on a
  ball joint, the halves held by ``<weld>``; one top-level body.

The delta and the leg are assembled in their reference pose (qpos0), where
MuJoCo completes the second anchor and the relative pose of each equality.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import mechanisms
from .tree import TreeMechanism, rod


def _with(mjcf: str, equality: list[str], actuated: list[str]) -> str:
    extra = ["  <equality>", *(f"    {e}" for e in equality), "  </equality>", "  <actuator>"]
    extra += [f'    <motor name="{j}_motor" joint="{j}"/>' for j in actuated] + ["  </actuator>"]
    return mjcf.replace("</mujoco>", "\n".join(extra) + "\n</mujoco>")


def _xyz(v) -> str:
    return " ".join(repr(float(x)) for x in v)


def four_bar() -> tuple[TreeMechanism, str]:
    tree = mechanisms.four_bar()
    return tree, _with(tree.mjcf(), ['<connect name="pin_C" site1="coupler_tip" site2="rocker_tip"/>'], tree.actuated)


def delta() -> tuple[TreeMechanism, str]:
    tree = mechanisms.delta()
    rods = {b.name: b for b in tree.bodies}
    equality = []
    for k, (name, _, end, platform_site) in enumerate(tree.closures):
        rod_body = end[: -len("_end")]
        if k == 0:
            equality.append(f'<connect name="{name}" site1="{end}" site2="{platform_site}"/>')
        else:
            equality.append(f'<connect name="{name}" body1="{rod_body}" body2="platform" anchor="{_xyz(rods[rod_body].sites[end])}"/>')
    return tree, _with(tree.mjcf(), equality, tree.actuated)


def weld_leg() -> tuple[TreeMechanism, str]:
    tree = mechanisms.leg()
    foot = next(b for b in tree.bodies if b.name == "foot")
    bodies, equality = [], []
    for body in tree.bodies:
        if not body.name.endswith("_rod"):
            bodies.append(body)
            continue
        side = body.name[: -len("_rod")]
        down = np.asarray(body.sites[f"{side}_rod_end"])
        half = 0.5 * down
        attach = foot.sites[f"foot_{side}"]
        bodies.append(rod(f"{side}_rod_top", body.parent, body.joint, "ball", body.origin, half, 0.5 * body.mass,
                          sites={f"{side}_rod_middle_top": tuple(half)}))  # fmt: skip
        bodies.append(rod(f"{side}_rod_bottom", "foot", f"{side}_rod_foot", "ball", attach, -half, 0.5 * body.mass,
                          sites={f"{side}_rod_middle_bottom": tuple(-half)}))  # fmt: skip
        equality.append(f'<weld name="{side}_rod_weld" body1="{side}_rod_top" body2="{side}_rod_bottom" anchor="{_xyz(-half)}"/>')
    # mjcf() writes children after their parent: the foot's rod halves come after the foot.
    order = [b for b in bodies if not b.name.endswith("_rod_bottom")] + [b for b in bodies if b.name.endswith("_rod_bottom")]
    leg = TreeMechanism("weld_leg", order, [], list(tree.actuated))
    return leg, _with(leg.mjcf(), equality, leg.actuated)


MODELS = {"four_bar": four_bar, "delta": delta, "weld_leg": weld_leg}


def write(name: str, folder: Path) -> Path:
    """Write model ``name`` as ``<folder>/<name>.xml``."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.xml"
    path.write_text(MODELS[name]()[1])
    return path
