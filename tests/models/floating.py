"""A floating-base biped: a torso on a free-flyer with two of mechanisms.py's closed-loop legs.

Each leg is ``mechanisms.leg()`` (hip and knee pitch, a 2-DOF ankle driven
through two ball-jointed rods), its joints and frames prefixed ``l_``/``r_``
and hung from the torso 0.1 m either side. The torso's joint is written as a
URDF floating joint: loaded without ``root="free_flyer"`` it must be
refused. ``gepetto_digit_2legs`` is the folder of example-parallel-robots'
digit_like_2legs (a free-flyer root added by ``root="free_flyer"``), copied
under its BSD-3 licence (see LICENSE there).
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np

from . import mechanisms
from .partial import write
from .tree import Body, TreeMechanism

HIP_OFFSET = 0.1  # [m], each hip from the torso's centre
TORSO = {"mass": 8.0, "inertia": np.diag([0.12, 0.09, 0.05]), "com": (0.0, 0.0, 0.15)}
HEIGHT = 0.9  # [m], the torso's height in the reference pose

GEPETTO_DIGIT_2LEGS = Path(__file__).parent / "gepetto_digit_like_2legs"


def biped() -> TreeMechanism:
    """The torso (joint ``torso_free``) and two prefixed legs; closures and actuators of both legs."""
    bodies = [Body("torso", "world", "torso_free", "ball", (0.0, 0.0, HEIGHT), mass=TORSO["mass"], com=TORSO["com"],
                   inertia=TORSO["inertia"])]  # fmt: skip
    closures, actuated = [], []
    for prefix, y in (("l_", HIP_OFFSET), ("r_", -HIP_OFFSET)):
        leg = mechanisms.leg()
        names = {b.name for b in leg.bodies}
        for body in leg.bodies:
            b = copy.deepcopy(body)
            b.name, b.joint = prefix + b.name, prefix + b.joint
            if b.parent == "world":
                b.parent, b.origin = "torso", tuple(np.asarray(b.origin) + (0.0, y, 0.0))
            elif b.parent in names:
                b.parent = prefix + b.parent
            b.sites = {prefix + site: xyz for site, xyz in b.sites.items()}
            bodies.append(b)
        closures += [(prefix + name, kind, prefix + s1, prefix + s2) for name, kind, s1, s2 in leg.closures]
        actuated += [prefix + a for a in leg.actuated]
    return TreeMechanism("biped", bodies, closures, actuated)


def write_biped(folder: Path) -> tuple[Path, Path]:
    """The biped's URDF (torso on a floating joint) and closures TOML."""
    return write(biped(), folder, floating=("torso_free",))
