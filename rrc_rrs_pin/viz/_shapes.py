"""Stand-in visuals for a model that has none: a sphere at each joint, a capsule along each link.

A model loaded without visuals (``visuals=False``), or from an MJCF with no
geoms, still has its kinematic skeleton: every joint's origin, and the
placement of each child joint (and of any extra frame, such as a closure's
attachment point) in its parent joint. :func:`skeleton_visuals` turns that
skeleton into a :class:`pinocchio.GeometryModel` of coal primitives that
:class:`~rrc_rrs_pin.viz.MechanismViewer` shows like any other visuals.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
import pinocchio as pin

__all__ = ["skeleton_visuals"]

JOINT_COLOR = np.array([0.85, 0.35, 0.1, 1.0])
"""RGBA of the joint spheres."""

LINK_COLOR = np.array([0.3, 0.5, 0.8, 1.0])
"""RGBA of the link capsules."""

RADIUS_FRACTION = 0.05
"""Capsule radius over the median link length [-]; the spheres are twice as wide."""

SHORTEST_LINK = 1e-9
"""Segments shorter than this [m] get no capsule (a free-flyer sits on its parent)."""


def _segment_placement(end: np.ndarray) -> pin.SE3:
    """The placement, in the parent joint's frame, of a capsule from the origin to ``end``.

    coal's capsules lie along their own z axis, centred on their origin.
    """
    direction = end / np.linalg.norm(end)
    rotation = pin.Quaternion.FromTwoVectors(np.array([0.0, 0.0, 1.0]), direction).matrix()
    return pin.SE3(rotation, 0.5 * end)


def skeleton_visuals(model: pin.Model, extra_frames: Iterable[int] = ()) -> pin.GeometryModel:
    """Spheres and capsules that draw ``model``'s kinematic tree.

    Geometry names: ``joint_<name>`` for the sphere on each joint (the
    universe has none), ``link_<parent>_<child>`` for the capsule from a
    joint to a child joint or to one of ``extra_frames``.

    Args:
        model: the kinematic tree.
        extra_frames: frame ids that also end a capsule from their parent
            joint, e.g. the closures' frames, so that a cut loop looks closed.

    Returns:
        A GeometryModel of coal spheres and capsules.
    """
    import coal  # pinocchio's geometry library, shipped with its wheel

    ends = [(model.parents[j], model.names[j], model.jointPlacements[j].translation) for j in range(1, model.njoints)]
    for f in extra_frames:
        frame = model.frames[f]
        ends.append((frame.parentJoint, frame.name, frame.placement.translation))
    lengths = [np.linalg.norm(p) for _, _, p in ends if np.linalg.norm(p) > SHORTEST_LINK]
    radius = RADIUS_FRACTION * (float(np.median(lengths)) if lengths else 1.0)

    visuals = pin.GeometryModel()

    def add(name: str, joint: int, placement: pin.SE3, shape, color: np.ndarray) -> None:
        geometry = pin.GeometryObject(name, joint, placement, shape)
        geometry.meshColor = color
        visuals.addGeometryObject(geometry)

    for j in range(1, model.njoints):
        add(f"joint_{model.names[j]}", j, pin.SE3.Identity(), coal.Sphere(2.0 * radius), JOINT_COLOR)
    for parent, child, end in ends:
        length = float(np.linalg.norm(end))
        if length > SHORTEST_LINK:
            add(f"link_{model.names[parent]}_{child}", parent, _segment_placement(end), coal.Capsule(radius, length), LINK_COLOR)
    return visuals
