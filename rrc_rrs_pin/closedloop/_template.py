"""Parameterised mechanisms: a URDF template with ``${name}`` placeholders, its closures and a parameter table.

A template is a small TOML file beside its URDF template and closures file::

    urdf = "five_bar.urdf.in"            # the URDF, with ${name} placeholders
    closures = "five_bar.closures.toml"  # the loop closures and actuation (see _spec)

    [parameters]                          # the design's free numbers: default and bounds [SI]
    l1 = { default = 0.25, bounds = [0.12, 0.40], unit = "m", doc = "crank length" }

    [derived]                             # placeholders computed from the parameters and masses, in file order
    c1 = "l1 / 2"                         # + - * / ** and sqrt, sin, cos, tan, atan2, pi

    [masses]                              # the design rule for masses and inertias, as data
    m1 = { value = 1.0, follows = "l1", law = "length" }           # 1.0 kg at l1's default, m ~ l1
    I1 = { value = 5.2e-3, follows = "l1", law = "length_cubed" }  # J ~ l1^3 (a bar whose mass follows its length)
    mp = { value = 0.1, law = "explicit" }                         # whatever the lengths

    [modes]                               # optional working modes: a guess of the passive joints per branch
    out = { left_elbow = -1.3, right_elbow = 1.3 }

The convention is ``${name}``: a dollar, braces and one identifier, nothing
else (no expressions in the URDF; they go in [derived], so that the URDF stays
readable and every number has a name). A placeholder with no value, or a
value whose name the template does not declare, is refused in one line.
Values are written with ``repr``, the shortest text that reads back to the
same double, so a design loads with its very own numbers.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ._errors import ParameterError, unknown_name_message
from ._placeholders import IDENTIFIER, evaluate_expression, render_template

MASS_LAWS = {"explicit": 0, "length": 1, "length_squared": 2, "length_cubed": 3}
"""How a mass or inertia follows its length: value * (length / default length) ** power."""


@dataclasses.dataclass(frozen=True)
class TemplateParameter:
    """One free number of a template.

    Attributes:
        name: the placeholder.
        default: its value in the template's reference design [SI].
        low, high: its bounds, low <= default <= high [SI].
        unit: its unit, for reports.
        doc: what it is.
    """

    name: str
    default: float
    low: float
    high: float
    unit: str = ""
    doc: str = ""


@dataclasses.dataclass(frozen=True)
class MassRule:
    """A mass or inertia that follows a length: value * (length / its default) ** MASS_LAWS[law].

    Attributes:
        name: the placeholder.
        value: its value at the reference design [kg or kg m^2].
        law: a key of :data:`MASS_LAWS`.
        follows: the length parameter it follows ("" for "explicit").
    """

    name: str
    value: float
    law: str
    follows: str = ""


def _number(value: Any) -> bool:
    return not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)


@dataclasses.dataclass(frozen=True)
class Template:
    """A parameterised mechanism: URDF template, closures file, parameters, derived values and mass rules.

    Attributes:
        path: the template's TOML file.
        name: its name (the file's stem without ``.template``, or its ``name`` key).
        urdf: the URDF template's path.
        closures: the closures file's path.
        parameters: {name: TemplateParameter}, in file order.
        derived: {name: expression}, evaluated in file order.
        masses: {name: MassRule}.
        modes: {mode name: {passive joint: guess [rad or m]}}; empty when the template names none.
    """

    path: Path
    name: str
    urdf: Path
    closures: Path
    parameters: dict[str, TemplateParameter]
    derived: dict[str, str]
    masses: dict[str, MassRule]
    modes: dict[str, dict[str, float]]

    @classmethod
    def from_file(cls, path: str | Path) -> Template:
        """Read a template file.

        Raises:
            ParameterError: naming the file, the key and the rule broken.
        """
        import tomllib

        path = Path(path)
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except OSError as error:
            raise ParameterError(f"cannot read template {path}: {error.strerror or error}") from None
        except tomllib.TOMLDecodeError as error:
            raise ParameterError(f"template {path} is not valid TOML: {error}") from None
        keys = ("name", "urdf", "closures", "parameters", "derived", "masses", "modes")
        for key in data:
            if key not in keys:
                raise ParameterError(f"{path}: " + unknown_name_message("key", key, keys))
        for key in ("urdf", "closures"):
            if not isinstance(data.get(key), str):
                raise ParameterError(f"{path}: '{key}' must be the path of the {key} file, relative to the template")
        parameters: dict[str, TemplateParameter] = {}
        for name, entry in data.get("parameters", {}).items():
            where = f"{path} [parameters] {name}"
            if not IDENTIFIER.match(name):
                raise ParameterError(f"{where}: a parameter name must be an identifier")
            if not isinstance(entry, dict) or not _number(entry.get("default")):
                raise ParameterError(f"{where}: must be a table {{default = number, bounds = [low, high]}}")
            bounds = entry.get("bounds", [entry["default"], entry["default"]])
            if not (isinstance(bounds, list) and len(bounds) == 2 and all(map(_number, bounds)) and bounds[0] <= entry["default"] <= bounds[1]):
                raise ParameterError(f"{where}: 'bounds' must be [low, high] around the default {entry['default']!r}, got {bounds!r}")
            parameters[name] = TemplateParameter(name, float(entry["default"]), float(bounds[0]), float(bounds[1]),
                                         str(entry.get("unit", "")), str(entry.get("doc", "")))  # fmt: skip
        derived = {}
        for name, expression in data.get("derived", {}).items():
            if not IDENTIFIER.match(name) or not isinstance(expression, str) or name in parameters:
                raise ParameterError(f"{path} [derived] {name}: must be a new identifier = \"an expression\"")
            derived[name] = expression
        masses = {}
        for name, entry in data.get("masses", {}).items():
            where = f"{path} [masses] {name}"
            if not isinstance(entry, dict) or not _number(entry.get("value")) or entry.get("law") not in MASS_LAWS:
                raise ParameterError(f"{where}: must be {{value = number, law = {' | '.join(MASS_LAWS)}, follows = \"length\"}}")
            follows = entry.get("follows", "")
            if entry["law"] != "explicit" and follows not in parameters:
                raise ParameterError(f"{where}: follows " + unknown_name_message("parameter", str(follows), parameters))
            if name in parameters or name in derived:
                raise ParameterError(f"{where}: '{name}' is already a parameter or a derived value")
            masses[name] = MassRule(name, float(entry["value"]), entry["law"], follows)
        modes = {}
        for mode, joints in data.get("modes", {}).items():
            if not isinstance(joints, dict) or not joints or not all(map(_number, joints.values())):
                raise ParameterError(f"{path} [modes] {mode}: must be a table {{passive joint = guess, ...}}")
            modes[mode] = {joint: float(value) for joint, value in joints.items()}
        name = data.get("name", path.name.removesuffix(".toml").removesuffix(".template"))
        template = cls(path, str(name), path.parent / data["urdf"], path.parent / data["closures"], parameters, derived, masses, modes)
        template.placeholders()  # every derived expression evaluates at the defaults
        return template

    @property
    def defaults(self) -> dict[str, float]:
        """{name: default} of every parameter."""
        return {name: p.default for name, p in self.parameters.items()}

    def values(self, overrides: Mapping[str, float] | None = None, *, source: str | None = None) -> dict[str, float]:
        """Every parameter's value: the defaults with ``overrides``, each checked against its bounds.

        Raises:
            ParameterError: an override names no parameter, or lies outside its bounds.
        """
        source = source or str(self.path)
        values = self.defaults
        for name, value in (overrides or {}).items():
            if name not in self.parameters:
                raise ParameterError(f"{source}: template '{self.name}': " + unknown_name_message("parameter", name, self.parameters))
            p = self.parameters[name]
            if not _number(value) or not p.low <= value <= p.high:
                raise ParameterError(f"{source}: parameter {name} = {value!r} is outside its bounds [{p.low!r}, {p.high!r}] "
                                     f"{p.unit} (template {self.path})")  # fmt: skip
            values[name] = float(value)
        return values

    def placeholders(self, overrides: Mapping[str, float] | None = None) -> dict[str, float]:
        """Every placeholder's value: parameters, the mass rules, then the derived values (which may use both)."""
        names = self.values(overrides)
        for rule in self.masses.values():
            ratio = 1.0 if rule.law == "explicit" else names[rule.follows] / self.parameters[rule.follows].default
            names[rule.name] = rule.value * ratio ** MASS_LAWS[rule.law]
        for name, expression in self.derived.items():
            names[name] = evaluate_expression(expression, names, source=f"{self.path} [derived] {name}")
        return names

    def urdf_text(self, overrides: Mapping[str, float] | None = None) -> str:
        """The URDF of the design with these parameter values."""
        try:
            text = self.urdf.read_text(encoding="utf-8")
        except OSError as error:
            raise ParameterError(f"cannot read the URDF template {self.urdf}: {error.strerror or error}") from None
        return render_template(text, self.placeholders(overrides), source=str(self.urdf))

    def load(self, overrides: Mapping[str, float] | None = None, *, visuals: bool = False):
        """The Mechanism of the design with these parameter values (see ``load_mechanism``)."""
        from ._loading import load_mechanism  # the one upward edge: a template loads its own design

        return load_mechanism(self.urdf, self.closures, parameters=self.placeholders(overrides), visuals=visuals)


def load_template(path: str | Path) -> Template:
    """Read a template file (see the module docstring)."""
    return Template.from_file(path)
