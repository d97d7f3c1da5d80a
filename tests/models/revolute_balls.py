"""Test mechanisms whose ball joints are written as three revolutes through massless links, as URDF forces.

``expand_balls`` turns each "ball" body of a TreeMechanism into a chain of
three revolutes at the same point: the first keeps the ball's joint name,
the other two are ``<joint>_2`` and ``<joint>_3``, and the two links
between them are massless. The closures file then rewrites nothing.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .tree import Body, TreeMechanism

ORTHOGONAL = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
"""X-Y-Z axes: well away from gimbal lock at the neutral configuration (the axes are orthogonal there)."""


def near_lock(angle: float) -> tuple[tuple[float, float, float], ...]:
    """Z, X, then an axis ``angle`` [rad] from Z: the first and third nearly align, near gimbal lock."""
    return ((0.0, 0.0, 1.0), (1.0, 0.0, 0.0), (0.0, float(np.sin(angle)), float(np.cos(angle))))


def expand_balls(spec: TreeMechanism, axes=ORTHOGONAL) -> TreeMechanism:
    """The same mechanism with every ball joint as three revolutes about ``axes`` (body frames world-aligned)."""
    bodies = []
    for body in spec.bodies:
        if body.kind != "ball":
            bodies.append(body)
            continue
        links = [f"{body.name}_ball_link1", f"{body.name}_ball_link2"]
        joints = [body.joint, f"{body.joint}_2", f"{body.joint}_3"]
        parents = [body.parent, *links]
        for k in range(2):
            bodies.append(Body(links[k], parents[k], joints[k], "revolute", body.origin if k == 0 else (0.0, 0.0, 0.0),
                               axes[k], mass=0.0, inertia=np.zeros((3, 3))))  # fmt: skip
        bodies.append(dataclasses.replace(body, parent=links[1], joint=joints[2], kind="revolute", origin=(0.0, 0.0, 0.0), axis=axes[2]))
    return TreeMechanism(spec.name, bodies, spec.closures, spec.actuated)
