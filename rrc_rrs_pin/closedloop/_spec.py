"""Closures files: this project's TOML and Gepetto's ``robot.yaml``, read into one ClosureSpec.

TOML (this project's format)::

    actuated = ["crank_left", "crank_right"]     # actuated 1-DOF joints, in order

    [[closure]]
    name = "tip"          # a label for messages
    kind = "3d"           # "3d": the two frame origins coincide (a ball joint); "6d": a weld
    frame1 = "left_tip"
    frame2 = "right_tip"

    [joint_types]         # optional rewrites of URDF joints
    rod_top = "spherical" # -> pin.JointModelSpherical (URDF has no ball joint)

``robot.yaml`` (Gepetto's example-parallel-robots format)::

    closed_loop: [[left_tip, right_tip]]   # frame pairs
    type: [3D]                             # 3D or 6D, any case, one per pair
    name_mot: [crank_left, crank_right]    # actuated joints
    joint_name: [rod_top]                  # optional rewrites ...
    joint_type: [SPHERICAL]                # ... SPHERICAL or FIXED
"""

from __future__ import annotations

import dataclasses
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ._errors import ParameterError

CLOSURE_KINDS = {"3d": 3, "6d": 6}
"""Rows of each closure kind: a 3D point contact (a ball joint) or a 6D weld."""

JOINT_REWRITES = ("spherical", "fixed")
"""What a URDF joint may be rewritten to: a true ball joint, or locked at its neutral value."""


@dataclasses.dataclass(frozen=True)
class Closure:
    """One loop closure: two tree frames that the real mechanism holds together.

    Attributes:
        name: a label for messages and reaction wrenches.
        kind: "3d" keeps the two origins together; "6d" welds the two frames.
        frame1, frame2: the frame names; the reaction acts on frame1's body.
    """

    name: str
    kind: str
    frame1: str
    frame2: str

    @property
    def rows(self) -> int:
        """Constraint rows of this closure: 3 or 6."""
        return CLOSURE_KINDS[self.kind]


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
            closures.append(_closure(str(entry["name"]), entry["kind"], entry["frame1"], entry["frame2"], source))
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
        if not isinstance(data, Mapping):
            raise ParameterError(f"{path}: expected a mapping with closed_loop, type and name_mot")
        source = str(path)
        pairs = data.get("closed_loop") or []
        kinds = data.get("type") or []
        if not isinstance(pairs, list) or not isinstance(kinds, list) or len(pairs) != len(kinds):
            raise ParameterError(
                f"{source}: 'closed_loop' and 'type' must be lists of the same length (got {len(pairs)} and {len(kinds)})"
            )
        closures = []
        for k, (pair, kind) in enumerate(zip(pairs, kinds)):
            if not (isinstance(pair, list) and len(pair) == 2):
                raise ParameterError(f"{source}: closed_loop entry #{k + 1} must be a pair [frame1, frame2], got {pair!r}")
            closures.append(_closure(f"{pair[0]}-{pair[1]}", kind, pair[0], pair[1], source))
        actuated = _names(data.get("name_mot"), f"{source}: 'name_mot'")
        joints = data.get("joint_name") or []
        types = data.get("joint_type") or []
        if not isinstance(joints, list) or not isinstance(types, list) or len(joints) != len(types):
            raise ParameterError(f"{source}: 'joint_name' and 'joint_type' must be lists of the same length")
        return cls(tuple(closures), actuated, _rewrites(zip(joints, types), source))


def _read_text(path: Path) -> str:
    try:
        return path.read_text()
    except OSError as error:
        raise ParameterError(f"cannot read closures file {path}: {error.strerror or error}") from None
    except UnicodeDecodeError:
        raise ParameterError(f"closures file {path} is not a text file") from None


def _names(value: Any, what: str) -> tuple[str, ...]:
    if not isinstance(value, list) or not value or not all(isinstance(a, str) for a in value):
        raise ParameterError(f"{what} must be a non-empty list of joint names, got {value!r}")
    return tuple(value)


def _closure(name: str, kind: Any, frame1: Any, frame2: Any, source: str) -> Closure:
    if not isinstance(kind, str) or kind.lower() not in CLOSURE_KINDS:
        raise ParameterError(f"{source}: closure '{name}' has kind {kind!r}; valid kinds: 3d, 6d (any case)")
    return Closure(name, kind.lower(), str(frame1), str(frame2))


def _rewrites(items: Sequence[tuple[Any, Any]] | Any, source: str) -> tuple[tuple[str, str], ...]:
    out = []
    for joint, kind in items:
        if not isinstance(kind, str) or kind.lower() not in JOINT_REWRITES:
            raise ParameterError(f"{source}: joint '{joint}' has type {kind!r}; valid: SPHERICAL, FIXED (any case)")
        out.append((str(joint), kind.lower()))
    return tuple(out)
