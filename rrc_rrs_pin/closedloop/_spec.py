"""Closures files: this project's TOML and Gepetto's ``robot.yaml``, read into one ClosureSpec.

TOML (this project's format)::

    actuated = ["crank_left", "crank_right"]     # actuated 1-DOF joints, in order

    [[closure]]
    name = "tip"          # a label for messages
    kind = "3d"           # see CLOSURE_KINDS: 3d, 6d, hinge, cylinder, planar, distance
    frame1 = "left_tip"
    frame2 = "right_tip"
    # axis = [0, 0, 1]    # hinge, cylinder, planar: the joint axis (planar: the normal), frame1's axes
    # distance = 0.45     # distance: |p1 - p2| [m], > 0

    [joint_types]         # optional rewrites of URDF joints
    rod_top = "spherical" # -> pin.JointModelSpherical (URDF has no ball joint)
    knee = "ujoint_xy"    # -> pin.JointModelUniversal about the joint frame's x, then the turned y

``robot.yaml`` (Gepetto's example-parallel-robots format)::

    closed_loop: [[left_tip, right_tip]]   # frame pairs
    type: [3D]                             # 3D or 6D (or a kind below), any case, one per pair
    name_mot: [crank_left, crank_right]    # actuated joints
    joint_name: [rod_top]                  # optional rewrites ...
    joint_type: [SPHERICAL]                # ... SPHERICAL, FIXED or UJOINT_XY (any two axes)

Gepetto's format knows only 3D and 6D. This reader also takes the partial
kinds in ``type``, with two optional lists beside it, one entry per pair
(null where it does not apply): ``axis: [[0, 0, 1]]`` and ``distance: [0.45]``.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ._errors import ParameterError
from ._files import read_text_file

CLOSURE_KINDS = {"3d": 3, "6d": 6, "hinge": 5, "cylinder": 4, "planar": 3, "distance": 1}
"""Rows of each closure kind, i.e. the motions of frame2 relative to frame1 that it removes:
3d a ball joint (the origins coincide), 6d a weld, hinge a revolute about ``axis``,
cylinder a revolute and a slide along ``axis``, planar a planar joint of normal
``axis``, distance a rod with two ball ends (|p1 - p2| = ``distance``)."""

AXIAL_KINDS = ("hinge", "cylinder", "planar")
"""The kinds that take an ``axis`` (frame1's axes; default its z axis)."""

PARTIAL_KINDS = (*AXIAL_KINDS, "distance")
"""The kinds that Pinocchio's constraint models cannot hold (lcaba keeps 3 or 6 rows)."""

JOINT_REWRITES = ("spherical", "fixed", "ujoint")
"""What a URDF joint may be rewritten to: a true ball joint, locked at its neutral
value, or a universal joint ``ujoint_<a><b>`` (a, b two of x, y, z: about the
joint frame's a, then about the turned b, as Gepetto's UJOINT_XY)."""

AXIS_MIN_NORM = 1e-9
"""Shortest closure axis accepted before normalising [-]: shorter is no direction."""

UJOINT_AXES = ("x", "y", "z")
"""The axes a ujoint_<a><b> rewrite may name."""


DEFAULT_AXIS = (0.0, 0.0, 1.0)
"""The axis of a hinge, cylinder or planar closure that names none: frame1's z."""


@dataclasses.dataclass(frozen=True)
class Closure:
    """One loop closure: two tree frames that the real mechanism holds together.

    Attributes:
        name: a label for messages and reaction wrenches.
        kind: one of CLOSURE_KINDS: "3d" keeps the two origins together,
            "6d" welds the two frames, "hinge", "cylinder", "planar" and
            "distance" leave the motions of those joints free.
        frame1, frame2: the frame names; the reaction acts on frame1's body.
        axis: unit axis in frame1's axes (hinge, cylinder, planar), else None.
        distance: |p1 - p2| [m] (distance), else None.
    """

    name: str
    kind: str
    frame1: str
    frame2: str
    axis: tuple[float, float, float] | None = None
    distance: float | None = None

    @property
    def rows(self) -> int:
        """Constraint rows of this closure (see CLOSURE_KINDS)."""
        return CLOSURE_KINDS[self.kind]

    @property
    def partial(self) -> bool:
        """True for the kinds no Pinocchio constraint model holds (lcaba cannot take them)."""
        return self.kind in PARTIAL_KINDS


@dataclasses.dataclass(frozen=True)
class ClosureSpec:
    """The contents of a closures file.

    Attributes:
        closures: the loop closures, in the order of the constraint rows.
        actuated: the actuated joint names, in the order of tau.
        joint_types: URDF joint name -> rewrite ("spherical" or "fixed").
    """

    closures: tuple[Closure, ...]
    actuated: tuple[str, ...]
    joint_types: tuple[tuple[str, str], ...] = ()

    @classmethod
    def from_file(cls, path: str | Path) -> ClosureSpec:
        """Read a closures file: ``.yaml``/``.yml`` as Gepetto's robot.yaml, anything else as TOML.

        Raises:
            ParameterError: when the file is unreadable or malformed.
        """
        if not isinstance(path, (str, os.PathLike)):
            raise ParameterError(f"the closures file path must be a str or a path, got {path!r} ({type(path).__name__})")
        path = Path(path)
        if path.suffix.lower() in (".yaml", ".yml"):
            return cls.from_robot_yaml(path)
        return cls.from_toml(path)

    @classmethod
    def from_toml(cls, path: str | Path) -> ClosureSpec:
        """Read this project's closures TOML (see the module docstring)."""
        path = Path(path)
        text = _read_text(path)
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as error:
            raise ParameterError(f"closures file {path} is not valid TOML: {error}") from None
        except RecursionError:
            raise ParameterError(f"closures file {path} nests tables or arrays too deeply to read") from None
        except ValueError as error:  # an integer past Python's int-string limit
            raise ParameterError(f"closures file {path} holds a value that cannot be read: {str(error).split(';')[0]}") from None
        return cls.from_mapping(data, source=str(path))

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], *, source: str = "closures") -> ClosureSpec:
        """Build from a parsed TOML mapping; raises ParameterError naming the bad entry."""
        unknown = sorted(set(data) - {"actuated", "closure", "joint_types"})
        if unknown:
            raise ParameterError(f"{source}: unknown key(s) {', '.join(unknown)} (valid: actuated, closure, joint_types)")
        actuated = _names(data.get("actuated"), f"{source}: 'actuated'")
        entries = data.get("closure", [])
        if not isinstance(entries, list):
            raise ParameterError(f"{source}: 'closure' must be an array of tables ([[closure]])")
        closures = []
        for k, entry in enumerate(entries):
            if not isinstance(entry, Mapping):
                raise ParameterError(f"{source}: closure #{k + 1} must be a table")
            missing = [key for key in ("name", "kind", "frame1", "frame2") if key not in entry]
            if missing:
                raise ParameterError(f"{source}: closure #{k + 1} lacks {', '.join(missing)}")
            unknown = sorted(set(entry) - {"name", "kind", "frame1", "frame2", "axis", "distance"})
            if unknown:
                raise ParameterError(f"{source}: closure '{entry['name']}' has unknown key(s) {', '.join(unknown)} (valid: name, kind, frame1, frame2, axis, distance)")
            closures.append(
                _closure(str(entry["name"]), entry["kind"], entry["frame1"], entry["frame2"], source, entry.get("axis"), entry.get("distance"))
            )
        rewrites = data.get("joint_types", {})
        if not isinstance(rewrites, Mapping):
            raise ParameterError(f"{source}: 'joint_types' must be a table of joint = type")
        return cls(tuple(closures), actuated, _rewrites(rewrites.items(), source))

    @classmethod
    def from_robot_yaml(cls, path: str | Path) -> ClosureSpec:
        """Read a Gepetto-style robot.yaml (see the module docstring); needs PyYAML."""
        path = Path(path)
        text = _read_text(path)
        try:
            import yaml
        except ImportError:
            raise ParameterError(f"reading {path} needs PyYAML: pip install pyyaml") from None
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as error:
            raise ParameterError(f"{path} is not valid YAML: {str(error).splitlines()[0]}") from None
        except RecursionError:
            raise ParameterError(f"{path} nests mappings or lists too deeply to read") from None
        if not isinstance(data, Mapping):
            raise ParameterError(f"{path}: expected a mapping with closed_loop, type and name_mot")
        source = str(path)
        pairs = data.get("closed_loop") or []
        kinds = data.get("type") or []
        if not isinstance(pairs, list) or not isinstance(kinds, list) or len(pairs) != len(kinds):
            raise ParameterError(
                f"{source}: 'closed_loop' and 'type' must be lists of the same length (got {len(pairs)} and {len(kinds)})"
            )
        extras = {}
        for key in ("axis", "distance"):
            extras[key] = data.get(key) or [None] * len(pairs)
            if not isinstance(extras[key], list) or len(extras[key]) != len(pairs):
                raise ParameterError(f"{source}: '{key}' must be a list with one entry (or null) per closed_loop pair")
        closures = []
        for k, (pair, kind) in enumerate(zip(pairs, kinds)):
            if not (isinstance(pair, list) and len(pair) == 2):
                raise ParameterError(f"{source}: closed_loop entry #{k + 1} must be a pair [frame1, frame2], got {pair!r}")
            closures.append(_closure(f"{pair[0]}-{pair[1]}", kind, pair[0], pair[1], source, extras["axis"][k], extras["distance"][k]))
        actuated = _names(data.get("name_mot"), f"{source}: 'name_mot'")
        joints = data.get("joint_name") or []
        types = data.get("joint_type") or []
        if not isinstance(joints, list) or not isinstance(types, list) or len(joints) != len(types):
            raise ParameterError(f"{source}: 'joint_name' and 'joint_type' must be lists of the same length")
        return cls(tuple(closures), actuated, _rewrites(zip(joints, types), source))


def _read_text(path: Path) -> str:
    return read_text_file(path, "closures file")


def _names(value: Any, what: str) -> tuple[str, ...]:
    if not isinstance(value, list) or not value or not all(isinstance(a, str) for a in value):
        raise ParameterError(f"{what} must be a non-empty list of joint names, got {value!r}")
    return tuple(value)


def _closure(name: str, kind: Any, frame1: Any, frame2: Any, source: str, axis: Any = None, distance: Any = None) -> Closure:
    if not isinstance(kind, str) or kind.lower() not in CLOSURE_KINDS:
        raise ParameterError(f"{source}: closure '{name}' has kind {kind!r}; valid kinds: {', '.join(CLOSURE_KINDS)} (any case)")
    kind = kind.lower()
    where = f"{source}: closure '{name}'"
    if kind in AXIAL_KINDS:
        axis = unit_axis(DEFAULT_AXIS if axis is None else axis, f"{where} ({kind})")
    elif axis is not None:
        raise ParameterError(f"{where}: a {kind} closure takes no axis (only {', '.join(AXIAL_KINDS)} do)")
    if kind == "distance":
        distance = positive_distance(distance, where)
    elif distance is not None:
        raise ParameterError(f"{where}: a {kind} closure takes no distance (only distance closures do)")
    return Closure(name, kind, str(frame1), str(frame2), axis, distance)


def unit_axis(axis: Any, where: str) -> tuple[float, float, float]:
    """``axis`` as a unit 3-tuple; ParameterError naming it when it is not a nonzero finite 3-vector."""
    try:
        a = [float(x) for x in axis]
    except (TypeError, ValueError):
        raise ParameterError(f"{where}: axis {axis!r} must be 3 numbers") from None
    norm = math.sqrt(sum(x * x for x in a)) if len(a) == 3 else 0.0
    if len(a) != 3 or not math.isfinite(norm):
        raise ParameterError(f"{where}: axis {axis!r} must be 3 finite numbers")
    if not norm > AXIS_MIN_NORM:
        raise ParameterError(f"{where}: axis {a!r} has length {norm:.3g}; it must be longer than {AXIS_MIN_NORM:g}")
    return tuple(x / norm for x in a)


def positive_distance(distance: Any, where: str) -> float:
    """``distance`` as a float [m]; ParameterError naming it unless finite and > 0."""
    if distance is None:
        raise ParameterError(f"{where}: a distance closure needs 'distance' = |p1 - p2| [m]")
    try:
        d = float(distance)
    except (TypeError, ValueError):
        raise ParameterError(f"{where}: distance {distance!r} must be a number [m]") from None
    if not (math.isfinite(d) and d > 0.0):
        raise ParameterError(f"{where}: distance {d!r} m must be finite and > 0 (a rod of zero length closes nothing)")
    return d


def _rewrite_kind(kind: Any) -> str | None:
    """The normalised rewrite ("spherical", "fixed", "ujoint_xy", ...), or None if not one."""
    if not isinstance(kind, str):
        return None
    kind = kind.lower()
    if kind in ("spherical", "fixed"):
        return kind
    if kind.startswith("ujoint_") and len(kind) == 9 and kind[7] in UJOINT_AXES and kind[8] in UJOINT_AXES and kind[7] != kind[8]:
        return kind
    return None


def _rewrites(items: Sequence[tuple[Any, Any]] | Any, source: str) -> tuple[tuple[str, str], ...]:
    out = []
    for joint, kind in items:
        rewrite = _rewrite_kind(kind)
        if rewrite is None:
            raise ParameterError(
                f"{source}: joint '{joint}' has type {kind!r}; valid: SPHERICAL, FIXED, UJOINT_<a><b> with a, b two different "
                "of X, Y, Z (e.g. UJOINT_XY), any case"
            )
        out.append((str(joint), rewrite))
    return tuple(out)
