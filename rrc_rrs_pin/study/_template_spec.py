"""A study file of any mechanism: a template, its task, a trajectory, a grid, a design space and the objectives.

A study file with a [mechanism] table studies a parameterised mechanism
(see :mod:`rrc_rrs_pin.closedloop._template`); without one it is today's
2-RRC/1-RRS study (see _spec), and ``template = "rrc_rrs"`` names that one
explicitly (its closed form stays the fast route: the file is read as a
2-RRC/1-RRS study, bit for bit). Every key::

    [mechanism]
    template = "five_bar"        # a shipped template (examples/<name>/<name>.template.toml) or a path
    mode = "out"                 # a working mode of the template's [modes] (default: its first, if any)
    [mechanism.parameters]       # the base design; the others keep the template's defaults
    l1 = 0.25

    [task]
    frame = "left_tip"           # the end frame
    coordinates = ["x", "z"]     # the pose coordinates it controls (x y z rx ry rz)
    home = [0.0, 0.4]            # a pose on the mode's branch: the maps flood from it [m, rad]
    length = 0.3                 # characteristic length of the conditioning index [m]

    [trajectory]
    space = "task"               # a cycloid of the end frame, or "joint": of the actuators
    start = [-0.1, 0.35]         # [m, rad] (task) or [rad, m] (joint)
    end = [0.1, 0.45]
    duration = 1.0               # [s]
    samples = 101

    [workspace]
    bounds = [[-0.6, 0.6], [-0.2, 0.7]]   # per task coordinate [m, rad]
    points = [25, 19]
    singular_tolerance = 0.05    # kappa below it: singular [-]
    slices = [0.0]               # 3-coordinate tasks: values of the last coordinate of the PNG slices

    [study]                      # the design space of a sweep and an optimisation
    method = "lhs"               # or "grid"
    designs = 16
    levels = 3
    seed = 1
    [study.bounds]
    l1 = [0.18, 0.32]            # a template parameter, within the template's own bounds [SI]

    [optimize]
    objectives = { peak_tau = "min", workspace_volume = "max" }
    margin = 0.2                 # kappa along the trajectory and over the box, at least [-]
    box_centre = [0.0, 0.4]
    box_half_width = [0.05, 0.05]
    box_points = 3
    torque_limit = 30.0          # peak |tau| of every actuator, at most [N m or N] (optional)
    population = 16              # NSGA-II
    generations = 8
    seed = 1
    [[optimize.linear]]          # sum(coefficients * parameters) <= upper (any number of them)
    coefficients = { l1 = 1.0, l2 = -1.0 }
    upper = 0.0

    [robustness]                 # Monte-Carlo of one design under manufacturing tolerances
    samples = 32
    seed = 1
    design = { l1 = 0.26 }       # default: the base design
    [robustness.tolerances]
    l1 = { distribution = "uniform", half_width = 0.001 }   # [SI]
    l2 = { distribution = "normal", sigma = 0.0005 }
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ..closedloop._task import COORDINATES, Task
from ..closedloop._template import Template
from ..errors import ParameterError, unknown_name_message
from ..tomlfile import read_toml
from ._spec import DesignSampling, StudyError, _is_number, _Table, require_table

PAPER_TEMPLATE = "rrc_rrs"
"""The template name of the paper's 2-RRC/1-RRS: its study keeps the closed-form route (see _spec)."""

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
"""Where the shipped templates live: examples/<name>/<name>.template.toml."""

TEMPLATE_TABLES = ("mechanism", "task", "trajectory", "workspace", "study", "optimize", "robustness")

LOWER_IS_BETTER = ("peak_tau", "rms_tau", "energy", "peak_power")
HIGHER_IS_BETTER = ("margin", "box_margin", "workspace_volume", "reachable_volume")


GRID_COUNT_METRICS = ("workspace_volume", "reachable_volume")
"""Metrics that count grid poses: piecewise constant in the parameters, so they have no finite-difference slope."""

NOT_DIFFERENTIABLE = "not differentiable (grid count)"
"""The sensitivity table's entry for a :data:`GRID_COUNT_METRICS` objective, in place of a meaningless 0."""


def template_metrics(actuators: int) -> tuple[str, ...]:
    """The figures of merit of a design of a mechanism with this many actuators (see _template_design)."""
    per = [f"{m}{i + 1}" for m in ("peak_tau", "rms_tau", "energy") for i in range(actuators)]
    return ("margin", "margin_time", "box_margin", "workspace_volume", "reachable_volume",
            "peak_tau", "energy", "peak_power", *per)  # fmt: skip


def metric_sense(metric: str) -> str | None:
    """"min" or "max": how a metric improves; None for one that is no objective (margin_time)."""
    if metric in HIGHER_IS_BETTER:
        return "max"
    if metric.rstrip("0123456789") in LOWER_IS_BETTER:
        return "min"
    return None


def shipped_templates() -> dict[str, Path]:
    """{name: path} of the templates in examples/."""
    return {p.name.removesuffix(".template.toml"): p for p in sorted(EXAMPLES.glob("*/*.template.toml"))}


def find_template(name: str, source: str, study_path: Path) -> Template:
    """The template a study names: a shipped one by name, or a file relative to the study file."""
    shipped = shipped_templates()
    if name in shipped:
        return Template.from_file(shipped[name])
    path = (study_path.parent / name) if not Path(name).is_absolute() else Path(name)
    if name.endswith(".toml") and path.is_file():
        return Template.from_file(path)
    raise StudyError(f"{source}: template = {name!r}: " + unknown_name_message("template", name, [*shipped, PAPER_TEMPLATE])
                     + "; or give the path of a .template.toml file")  # fmt: skip


@dataclasses.dataclass(frozen=True)
class TrajectorySpec:
    """A cycloid in task or joint space (see closedloop._trajectory)."""

    space: str
    start: np.ndarray
    end: np.ndarray
    duration: float
    samples: int


@dataclasses.dataclass(frozen=True)
class GridSpec:
    """The task-space grid of the maps and of each design's workspace volume."""

    bounds: np.ndarray
    points: tuple[int, ...]
    singular_tolerance: float
    slices: tuple[float, ...]

    @property
    def volume(self) -> float:
        """The grid box's volume [m^nx, with rad for a rotation]."""
        return float(np.prod(self.bounds[:, 1] - self.bounds[:, 0]))


TemplateSpace = DesignSampling
"""A template study's design space: template parameters, their bounds (within the template's), the sampling."""


@dataclasses.dataclass(frozen=True)
class Objectives:
    """The multi-objective problem: objectives, constraints, and NSGA-II's budget.

    Attributes:
        senses: {metric: "min" | "max"}, in file order.
        margin: the least kappa required along the trajectory and over the box [-].
        box_centre, box_half_width: the task box that must keep the margin, shape (nx,).
        box_points: grid points per axis of the box.
        torque_limit: the largest peak |tau| allowed, or inf.
        linear: [(coefficients {name: c}, upper)], each sum(c * parameter) <= upper.
        population, generations, seed: NSGA-II's.
    """

    senses: dict[str, str]
    margin: float
    box_centre: np.ndarray
    box_half_width: np.ndarray
    box_points: int
    torque_limit: float
    linear: tuple[tuple[dict[str, float], float], ...]
    population: int
    generations: int
    seed: int


@dataclasses.dataclass(frozen=True)
class Tolerance:
    """A manufacturing tolerance of one parameter: uniform +- half_width, or normal of sigma [SI]."""

    distribution: str
    width: float


@dataclasses.dataclass(frozen=True)
class Robustness:
    """The Monte-Carlo study: the design, the tolerances, the number of samples and the seed."""

    design: dict[str, float]
    tolerances: dict[str, Tolerance]
    samples: int
    seed: int


@dataclasses.dataclass(frozen=True)
class TemplateStudy:
    """A parsed study file of a template (module docstring).

    Attributes:
        path: the file.
        data: the file's tables as read (a Pareto design's config is this with other parameters).
        template: the mechanism's template.
        base: the base design's parameter values {name: value} (every parameter).
        mode: the working mode's name, or None.
        task: the end frame and its coordinates.
        home: the home pose, shape (nx,).
        trajectory, workspace: the motion and the grid.
        space, optimize, robustness: None without their tables.
        fingerprint: a hash of the file's content, which a resumed sweep checks.
    """

    path: Path
    data: dict[str, Any]
    template: Template
    base: dict[str, float]
    mode: str | None
    task: Task
    home: np.ndarray
    trajectory: TrajectorySpec
    workspace: GridSpec
    space: TemplateSpace | None
    optimize: Objectives | None
    robustness: Robustness | None
    fingerprint: str

    def require(self, table: str, verb: str) -> None:
        """Raise a StudyError when the verb's table is missing."""
        require_table(self, table, verb, "rrc_rrs_pin/configs/studies/five_bar.toml")

    @property
    def guess(self) -> dict[str, float]:
        """The mode's guess of its passive joints ({} without a mode)."""
        return self.template.modes.get(self.mode, {}) if self.mode else {}


def _vector(t: _Table, key: str, size: int, default=None) -> np.ndarray:
    if key not in t.data and default is None:
        raise StudyError(f"{t.source}: '{key}' is required: a list of {size} numbers")
    return t.vector(key, default, size)


def _parameters(data: Any, template: Template, source: str) -> dict[str, float]:
    if not isinstance(data, dict):
        raise StudyError(f"{source}: must be a table of parameter = value")
    try:
        return template.values(data, source=source)
    except ParameterError as error:
        raise StudyError(str(error)) from None


def _task(data: dict, source: str, template: Template) -> tuple[Task, np.ndarray]:
    t = _Table(data, f"{source} [task]", ("frame", "coordinates", "home", "length", "held"))
    if not isinstance(data.get("frame"), str):
        raise StudyError(f"{source} [task]: 'frame' is required: the end frame's name in the template's URDF")
    coordinates = data.get("coordinates")
    if not (isinstance(coordinates, list) and coordinates and all(isinstance(c, str) for c in coordinates)):
        raise StudyError(f"{source} [task]: 'coordinates' must be a list of names from {', '.join(COORDINATES)}, got {coordinates!r}")
    for name in coordinates:
        if name not in COORDINATES:
            raise StudyError(f"{source} [task] coordinates: " + unknown_name_message("coordinate", name, COORDINATES))
    held = data.get("held", {})
    if not (isinstance(held, dict) and all(_is_number(v) for v in held.values())):
        raise StudyError(f"{source} [task]: 'held' must be a table of coordinate = value [m, rad], e.g. {{ rx = 0.0 }}, got {held!r}")
    for name in held:
        if name not in COORDINATES:
            raise StudyError(f"{source} [task] held: " + unknown_name_message("coordinate", name, COORDINATES))
        if name in coordinates:
            raise StudyError(f"{source} [task] held: '{name}' is a task coordinate; a held one is one the mechanism keeps")
        if not math.isfinite(held[name]):
            raise StudyError(f"{source} [task] held: '{name}' must be finite, got {held[name]!r}")
    task = Task(data["frame"], tuple(coordinates), t.number("length", 1.0, positive=True), held)
    return task, _vector(t, "home", len(coordinates))


def _trajectory(data: dict, source: str, nx: int, na: int) -> TrajectorySpec:
    t = _Table(data, f"{source} [trajectory]", ("space", "start", "end", "duration", "samples"))
    space = t.choice("space", "task", ("task", "joint"))
    size = nx if space == "task" else na
    return TrajectorySpec(space, _vector(t, "start", size), _vector(t, "end", size), t.number("duration", 1.0, positive=True),
                          t.integer("samples", 101, low=3))  # fmt: skip


def _grid(data: dict, source: str, home: np.ndarray) -> GridSpec:
    nx = len(home)
    t = _Table(data, f"{source} [workspace]", ("bounds", "points", "singular_tolerance", "slices"))
    bounds = data.get("bounds")
    if not (isinstance(bounds, list) and len(bounds) == nx and all(isinstance(b, list) and len(b) == 2 and all(map(_is_number, b))
                                                                 and b[0] < b[1] for b in bounds)):  # fmt: skip
        raise StudyError(f"{source} [workspace]: 'bounds' must be {nx} pairs [low, high] with low < high, one per task coordinate, got {bounds!r}")
    points = t.vector("points", [11] * nx, nx)
    if not all(p == int(p) and p >= 2 for p in points):
        raise StudyError(f"{source} [workspace]: 'points' must be {nx} integers >= 2, got {data.get('points')!r}")
    bounds = np.array(bounds, dtype=float)
    slices = data.get("slices", [float(np.mean(bounds[-1]))])
    if not (isinstance(slices, list) and slices and all(map(_is_number, slices))):
        raise StudyError(f"{source} [workspace]: 'slices' must be a list of numbers, got {slices!r}")
    tolerance = t.number("singular_tolerance", 0.05, low=0.0)
    if tolerance >= 1.0:
        raise StudyError(f"{source} [workspace]: 'singular_tolerance' must be < 1 (kappa is in [0, 1]), got {tolerance!r}")
    return GridSpec(bounds, tuple(int(p) for p in points), tolerance, tuple(float(s) for s in slices))


def _space(data: dict, source: str, template: Template) -> TemplateSpace:
    t = _Table(data, f"{source} [study]", ("method", "designs", "levels", "seed", "bounds"))
    bounds_data = data.get("bounds", {})
    if not isinstance(bounds_data, dict) or not bounds_data:
        raise StudyError(f"{source}: [study.bounds] must list at least one template parameter, e.g. l1 = [0.2, 0.3]")
    bt = _Table(bounds_data, f"{source} [study.bounds]", tuple(template.parameters))
    bounds = {}
    for name in bounds_data:
        low, high = bt.interval(name, None)
        p = template.parameters[name]
        if low < p.low or high > p.high:
            raise StudyError(f"{source} [study.bounds]: {name} = [{low!r}, {high!r}] leaves the template's bounds "
                             f"[{p.low!r}, {p.high!r}] {p.unit} ({template.path})")  # fmt: skip
        bounds[name] = (low, high)
    return TemplateSpace(bounds, t.choice("method", "lhs", ("lhs", "grid")), t.integer("designs", 16, low=1),
                         t.integer("levels", 3, low=2), t.integer("seed", 1, low=0))  # fmt: skip


def _objectives(data: dict, source: str, metrics: tuple[str, ...], home: np.ndarray, space: TemplateSpace | None) -> Objectives:
    t = _Table(data, f"{source} [optimize]", ("objectives", "margin", "box_centre", "box_half_width", "box_points",
                                              "torque_limit", "population", "generations", "seed", "linear"))  # fmt: skip
    senses = data.get("objectives")
    if not isinstance(senses, dict) or not senses:
        raise StudyError(f"{source} [optimize]: 'objectives' must be a table {{metric = \"min\" | \"max\"}}, got {senses!r}")
    for metric, sense in senses.items():
        if metric not in metrics or metric_sense(metric) is None:
            raise StudyError(f"{source} [optimize] objectives: {metric} = {sense!r}: "
                             + unknown_name_message("metric", metric, [m for m in metrics if metric_sense(m)]))  # fmt: skip
        if sense not in ("min", "max"):
            raise StudyError(f"{source} [optimize] objectives: {metric} = {sense!r} must be \"min\" or \"max\"")
    nx = len(home)
    linear = []
    for k, entry in enumerate(data.get("linear", [])):
        where = f"{source} [[optimize.linear]] #{k + 1}"
        coefficients = entry.get("coefficients") if isinstance(entry, dict) else None
        if not (isinstance(coefficients, dict) and coefficients and all(map(_is_number, coefficients.values()))
                and _is_number(entry.get("upper"))):  # fmt: skip
            raise StudyError(f"{where}: must be {{coefficients = {{parameter = number, ...}}, upper = number}}, got {entry!r}")
        names = space.names if space is not None else ()
        for name in coefficients:
            if name not in names:
                raise StudyError(f"{where} coefficients: " + unknown_name_message("design variable", name, names))
        linear.append(({n: float(c) for n, c in coefficients.items()}, float(entry["upper"])))
    return Objectives(
        {m: s for m, s in senses.items()}, t.number("margin", 0.2, low=0.0), t.vector("box_centre", home, nx),
        t.vector("box_half_width", [0.0] * nx, nx), t.integer("box_points", 3, low=2),
        t.number("torque_limit", math.inf, positive=True) if "torque_limit" in data else math.inf, tuple(linear),
        t.integer("population", 16, low=4), t.integer("generations", 8, low=1), t.integer("seed", 1, low=0),
    )  # fmt: skip


def _robustness(data: dict, source: str, template: Template, base: dict[str, float]) -> Robustness:
    t = _Table(data, f"{source} [robustness]", ("samples", "seed", "design", "tolerances"))
    design = _parameters(data["design"], template, f"{source} [robustness] design") if "design" in data else dict(base)
    tolerances = {}
    table = data.get("tolerances", {})
    if not isinstance(table, dict) or not table:
        raise StudyError(f"{source}: [robustness.tolerances] must give at least one parameter's tolerance")
    for name, entry in table.items():
        where = f"{source} [robustness.tolerances] {name}"
        if name not in template.parameters:
            raise StudyError(f"{source} [robustness.tolerances]: " + unknown_name_message("parameter", name, template.parameters))
        kind = entry.get("distribution") if isinstance(entry, dict) else None
        key = {"uniform": "half_width", "normal": "sigma"}.get(kind)
        if key is None or set(entry) != {"distribution", key} or not _is_number(entry[key]) or entry[key] <= 0:
            raise StudyError(f"{where}: must be {{distribution = \"uniform\", half_width = > 0}} or "
                             f"{{distribution = \"normal\", sigma = > 0}}, got {entry!r}")  # fmt: skip
        tolerances[name] = Tolerance(kind, float(entry[key]))
    return Robustness(design, tolerances, t.integer("samples", 32, low=2), t.integer("seed", 1, low=0))


def is_template_study(data: dict) -> bool:
    """True for a study of a template other than the paper's."""
    return "mechanism" in data and not (isinstance(data["mechanism"], dict) and data["mechanism"].get("template") == PAPER_TEMPLATE)


def load_template_study(path: str | Path, data: dict | None = None) -> TemplateStudy:
    """Read and check a template study file (module docstring).

    Raises:
        StudyError: naming the file, the table, the key, the value and the rule broken.
    """
    path = Path(path)
    data = read_toml(path, "study file") if data is None else data
    source = str(path)
    for table, value in data.items():
        if table not in TEMPLATE_TABLES:
            raise StudyError(f"{path}: " + unknown_name_message("table", table, TEMPLATE_TABLES))
        if not isinstance(value, dict):
            raise StudyError(f"{path}: '{table}' must be a table, like [{table}]")
    for table in ("task", "trajectory", "workspace"):
        if table not in data:
            raise StudyError(f"{path}: a study of a template needs a [{table}] table (see rrc_rrs_pin/configs/studies/five_bar.toml)")
    mechanism = _Table(data["mechanism"], f"{source} [mechanism]", ("template", "mode", "parameters"))
    if not isinstance(mechanism.data.get("template"), str):
        raise StudyError(f"{source} [mechanism]: 'template' is required: a shipped template's name or a .template.toml path")
    try:
        template = find_template(mechanism.data["template"], f"{source} [mechanism]", path)
    except StudyError:
        raise
    except ParameterError as error:
        raise StudyError(f"{source} [mechanism]: {error}") from None
    base = _parameters(mechanism.data.get("parameters", {}), template, f"{source} [mechanism.parameters]")
    modes = tuple(template.modes)
    mode = mechanism.data.get("mode", modes[0] if modes else None)
    if mode is not None and mode not in modes:
        raise StudyError(f"{source} [mechanism] mode = {mode!r}: " + unknown_name_message("working mode", str(mode), modes))
    task, home = _task(data["task"], source, template)
    from ..closedloop._spec import ClosureSpec

    actuators = len(ClosureSpec.from_file(template.closures).actuated)
    trajectory = _trajectory(data["trajectory"], source, len(home), actuators)
    workspace = _grid(data["workspace"], source, home)
    space = _space(data["study"], source, template) if "study" in data else None
    optimize = _objectives(data["optimize"], source, template_metrics(actuators), home, space) if "optimize" in data else None
    robustness = _robustness(data["robustness"], source, template, base) if "robustness" in data else None
    fingerprint = hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]
    return TemplateStudy(path, data, template, base, mode, task, home, trajectory, workspace, space, optimize, robustness, fingerprint)
