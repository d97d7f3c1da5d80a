"""A study file: the base run, the pose grid, the design space and the optimisation target, from TOML.

A study file is a run config (the [parameters], [trajectory] and [run] tables
that ``python -m rrc_rrs_pin.run --config`` reads, here the *base design*)
plus up to three tables of its own, each optional:

    [workspace]                  # the pose grid of the maps and of each design's volume
    x = [-0.2, 0.2]              # x_p bounds [m]
    z = [0.0, 0.45]              # z_p bounds [m]
    gamma = [-0.5, 0.5]          # gamma bounds [rad]
    points = [41, 46, 11]        # grid points along x_p, z_p, gamma
    slices = [-0.1745, 0.0, 0.1745]   # gamma of the PNG slices [rad]
    modes = "all"                # or a list of names, e.g. ["RRR", "LRR"]
    acceleration = [1.0, 1.0, 5.0]    # envelope |x_ddot| [m/s^2, m/s^2, rad/s^2]
    singular_tolerance = 0.05    # |sin(alpha - theta)| or |det Jx| / b4 below it: singular
    centre = [0.0, 0.24, 0.0]    # centre of the largest box (default: the trajectory's mid pose)

    [study]                      # the design variables
    method = "lhs"               # or "grid"
    designs = 32                 # lhs: how many designs
    levels = 3                   # grid: values per variable
    seed = 1
    scale_link_masses = true     # a link's mass ~ its length, its inertia ~ length^3
    [study.bounds]
    l21 = [0.16, 0.26]           # a parameter of rrc_rrs_pin.rrc_rrs.parameters.Parameters [SI]
    [study.tied]
    l31 = "l21"                  # l31 takes l21's value in every design

    [optimize]
    objective = "peak_tau2"      # a metric name, or a table {metric = weight, ...}
    margin = 0.2                 # singularity margin required along the trajectory [-]
    box_centre = [0.0, 0.24, 0.0]
    box_half_width = [0.05, 0.06, 0.1745]
    box_points = 5               # per axis; every point must keep the margin
    popsize = 8
    maxiter = 20
    seed = 1
    tol = 0.0
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..rrc_rrs.config import DEFAULT_SAMPLES, RunConfig
from ..errors import ParameterError, unknown_name_message
from ..rrc_rrs.parameters import Parameters
from ..tomlfile import read_toml
from ..rrc_rrs.trajectory import trajectory_from_mapping
from ..rrc_rrs.working_modes import PAPER_MODE, WorkingMode

RUN_TABLES = ("parameters", "trajectory", "run")
"""The tables a run config has; a study file's base design."""

STUDY_TABLES = (*RUN_TABLES, "workspace", "study", "optimize")

METRICS = (
    "margin", "min_conditioning",
    "peak_tau1", "peak_tau2", "peak_tau3", "peak_tau",
    "rms_tau1", "rms_tau2", "rms_tau3",
    "energy1", "energy2", "energy3", "energy",
    "peak_power", "workspace_volume",
)  # fmt: skip
"""Figures of merit of a design on its trajectory (see _evaluate.DesignResult); any can be an objective term."""

KINEMATIC_LIMIT = 1e-6
"""The kinematics' own singularity tolerance: a map's singular band cannot be narrower, or its dynamics would raise."""


class StudyError(ParameterError):
    """A study file or a study's state (its output folder, its scheduler) is not usable."""


# --------------------------------------------------------------------------- value readers


class _Table:
    """One TOML table with typed getters whose errors name the file, the table and the key."""

    def __init__(self, data: Mapping[str, Any], source: str, keys: tuple[str, ...]):
        self.data, self.source = dict(data), source
        for key in self.data:
            if key not in keys:
                raise StudyError(f"{source}: " + unknown_name_message("key", key, keys))

    def _fail(self, key: str, what: str) -> StudyError:
        return StudyError(f"{self.source}: '{key}' must be {what}, got {self.data[key]!r}")

    def number(self, key: str, default: float, *, low: float = -math.inf, positive: bool = False) -> float:
        if key not in self.data:
            return default
        value = self.data[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise self._fail(key, "a finite number")
        if value < low or (positive and value <= 0):
            raise self._fail(key, "> 0" if positive else f">= {low:g}")
        return float(value)

    def integer(self, key: str, default: int, *, low: int) -> int:
        if key not in self.data:
            return default
        value = self.data[key]
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise self._fail(key, f"an integer >= {low}")
        return value

    def boolean(self, key: str, default: bool) -> bool:
        if key not in self.data:
            return default
        if not isinstance(self.data[key], bool):
            raise self._fail(key, "true or false")
        return self.data[key]

    def choice(self, key: str, default: str, choices: tuple[str, ...]) -> str:
        if key not in self.data:
            return default
        if self.data[key] not in choices:
            raise self._fail(key, " or ".join(repr(c) for c in choices))
        return self.data[key]

    def vector(self, key: str, default, length: int) -> np.ndarray:
        if key not in self.data:
            return np.array(default, dtype=float)
        value = self.data[key]
        if not (isinstance(value, list) and len(value) == length and all(_is_number(v) for v in value)):
            raise self._fail(key, f"a list of {length} finite numbers")
        return np.array(value, dtype=float)

    def interval(self, key: str, default) -> tuple[float, float]:
        low, high = self.vector(key, default, 2)
        if not low < high:
            raise self._fail(key, "[low, high] with low < high")
        return float(low), float(high)


def _is_number(value: Any) -> bool:
    return not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)


# --------------------------------------------------------------------------- the parts


@dataclasses.dataclass(frozen=True)
class WorkspaceSpec:
    """The pose grid of the maps (and of each design's workspace volume).

    Attributes:
        bounds: (low, high) of x_p [m], z_p [m] and gamma [rad], shape (3, 2).
        points: grid points along each axis.
        slices: gamma of the PNG map slices [rad].
        modes: the working modes mapped.
        acceleration: the envelope |x_ddot_j| <= a_j of the peak-torque map, shape (3,)
            [m/s^2, m/s^2, rad/s^2], taken at rest.
        singular_tolerance: a reachable pose whose singularity margin is below it is
            classed singular [-].
        centre: the centre of the largest centred box, shape (3,) [m, m, rad].
    """

    bounds: np.ndarray
    points: tuple[int, int, int]
    slices: tuple[float, ...]
    modes: tuple[WorkingMode, ...]
    acceleration: np.ndarray
    singular_tolerance: float
    centre: np.ndarray

    def axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The grid's x_p, z_p and gamma values, shapes (nx,), (nz,), (ng,)."""
        return tuple(np.linspace(lo, hi, n) for (lo, hi), n in zip(self.bounds, self.points))

    def poses(self) -> np.ndarray:
        """Every grid pose, shape (nx * nz * ng, 3), x_p slowest and gamma fastest."""
        x, z, g = np.meshgrid(*self.axes(), indexing="ij")
        return np.column_stack([x.ravel(), z.ravel(), g.ravel()])

    @property
    def volume(self) -> float:
        """The grid box's volume [m^2 rad]."""
        return float(np.prod(self.bounds[:, 1] - self.bounds[:, 0]))


@dataclasses.dataclass(frozen=True)
class DesignSampling:
    """The design variables, their bounds, and how a sweep samples them.

    Attributes:
        bounds: {name: (low, high)} of each design variable [SI].
        method: "lhs" (Latin hypercube) or "grid".
        designs: how many designs of a Latin hypercube.
        levels: values per variable of a grid.
        seed: the hypercube's seed.
    """

    bounds: dict[str, tuple[float, float]]
    method: str
    designs: int
    levels: int
    seed: int

    @property
    def names(self) -> tuple[str, ...]:
        """The design variables, in file order."""
        return tuple(self.bounds)


@dataclasses.dataclass(frozen=True)
class DesignSpace(DesignSampling):
    """The 2-RRC/1-RRS's design space: the sampling, and how a design's parameters follow from its variables.

    Attributes:
        base: the base design; every other parameter keeps its value.
        tied: {name: source}: ``name`` takes the value of ``source`` in every design.
        scale_link_masses: a link whose length changes keeps its linear density:
            m = m_base l / l_base and J = J_base (l / l_base)^3 (a slender bar).
    """

    base: Parameters = None
    tied: dict[str, str] = dataclasses.field(default_factory=dict)
    scale_link_masses: bool = True

    def parameters(self, values: Mapping[str, float]) -> Parameters:
        """The design's full parameters.

        Raises:
            ParameterError: when the design breaks a rule of Parameters (e.g. a
                leg too short to assemble).
        """
        changes = {name: float(values[name]) for name in self.names}
        for name, source in self.tied.items():
            changes[name] = changes.get(source, getattr(self.base, source))
        if self.scale_link_masses:
            for name in list(changes):
                if name[0] == "l" and name[1:] in _LINKS:
                    ratio = changes[name] / getattr(self.base, name)
                    changes.setdefault("m" + name[1:], getattr(self.base, "m" + name[1:]) * ratio)
                    changes.setdefault("J" + name[1:], getattr(self.base, "J" + name[1:]) * ratio**3)
        return self.base.replace(**changes)


_LINKS = ("11", "12", "21", "22", "31", "32")


@dataclasses.dataclass(frozen=True)
class OptimizeSpec:
    """The optimisation problem and the optimiser's budget.

    Attributes:
        weights: {metric: weight}; the objective is sum(weight * metric).
        margin: the singularity margin required at every trajectory sample [-].
        box_centre, box_half_width: the workspace box to cover, shape (3,) [m, m, rad].
        box_points: box grid points per axis; each must keep ``margin``.
        popsize, maxiter, seed, tol: scipy.optimize.differential_evolution's.
    """

    weights: dict[str, float]
    margin: float
    box_centre: np.ndarray
    box_half_width: np.ndarray
    box_points: int
    popsize: int
    maxiter: int
    seed: int
    tol: float

    def box_poses(self) -> np.ndarray:
        """The box's grid poses, shape (box_points^3, 3)."""
        axes = [np.linspace(c - h, c + h, self.box_points) for c, h in zip(self.box_centre, self.box_half_width)]
        return np.column_stack([a.ravel() for a in np.meshgrid(*axes, indexing="ij")])

    @property
    def objective_text(self) -> str:
        """The objective as text, e.g. "peak_tau2" or "1 * peak_tau + 0.1 * energy"."""
        if len(self.weights) == 1 and next(iter(self.weights.values())) == 1.0:
            return next(iter(self.weights))
        return " + ".join(f"{w:g} * {m}" for m, w in self.weights.items())


def require_table(study, table: str, verb: str, example: str) -> None:
    """StudyError naming the file, the verb and an example when ``study`` lacks the verb's table ([study] is its ``space``)."""
    if getattr(study, {"study": "space"}.get(table, table)) is None:
        raise StudyError(f"{study.path}: '{verb}' needs a [{table}] table (see {example})")


@dataclasses.dataclass(frozen=True)
class Study:
    """A parsed study file.

    Attributes:
        path: the file.
        run: the base design's run config (parameters, trajectory, mode, samples).
        run_tables: the [parameters], [trajectory] and [run] tables as read.
        workspace: the pose grid.
        space: the design space, or None without a [study] table.
        optimize: the optimisation, or None without an [optimize] table.
        fingerprint: a hash of the whole file's content, which a resumed sweep checks.
    """

    path: Path
    run: RunConfig
    run_tables: dict[str, dict]
    workspace: WorkspaceSpec
    space: DesignSpace | None
    optimize: OptimizeSpec | None
    fingerprint: str

    EXAMPLE = "rrc_rrs_pin/configs/studies/{verb}.toml"
    """The shipped study file a missing table's message points to."""

    def require(self, table: str, verb: str) -> None:
        """Raise a StudyError when the verb's table is missing."""
        require_table(self, table, verb, self.EXAMPLE.format(verb=verb))


# --------------------------------------------------------------------------- parsing


def _run_config(tables: dict[str, dict], source: str) -> RunConfig:
    params = Parameters.from_mapping(tables.get("parameters", {}), source=f"{source} [parameters]")
    trajectory = trajectory_from_mapping(tables.get("trajectory", {}), source=f"{source} [trajectory]")
    run = _Table(tables.get("run", {}), f"{source} [run]", ("working_mode", "samples"))
    mode = WorkingMode.from_name(run.data["working_mode"]) if "working_mode" in run.data else PAPER_MODE
    return RunConfig(params, trajectory, mode, run.integer("samples", DEFAULT_SAMPLES, low=2))


def _workspace(data: dict, source: str, run: RunConfig) -> WorkspaceSpec:
    t = _Table(data, f"{source} [workspace]",
               ("x", "z", "gamma", "points", "slices", "modes", "acceleration", "singular_tolerance", "centre"))  # fmt: skip
    bounds = np.array([t.interval("x", (-0.2, 0.2)), t.interval("z", (0.0, 0.45)), t.interval("gamma", (-0.5, 0.5))])
    points = t.vector("points", (41, 46, 11), 3)
    if not all(p == int(p) and p >= 2 for p in points):
        raise t._fail("points", "3 integers >= 2")
    slices = data.get("slices", [-math.pi / 18, 0.0, math.pi / 18])
    if not (isinstance(slices, list) and slices and all(_is_number(s) for s in slices)):
        raise StudyError(f"{source} [workspace]: 'slices' must be a non-empty list of gamma values [rad], got {slices!r}")
    modes = data.get("modes", "all")
    if modes == "all":
        modes = WorkingMode.all()
    elif isinstance(modes, list) and modes:
        modes = tuple(WorkingMode.from_name(m) for m in modes)
    else:
        raise StudyError(f"{source} [workspace]: 'modes' must be \"all\" or a list of names like [\"RRR\"], got {modes!r}")
    tolerance = t.number("singular_tolerance", 0.05, positive=True)
    if tolerance < KINEMATIC_LIMIT:
        raise StudyError(f"{source} [workspace]: 'singular_tolerance' must be >= {KINEMATIC_LIMIT:g}, got {tolerance!r}")
    mid = run.trajectory.sample([0.5 * run.trajectory.duration]).pose[0]
    acceleration = t.vector("acceleration", (1.0, 1.0, 5.0), 3)
    if np.any(acceleration < 0):
        raise t._fail("acceleration", "3 numbers >= 0")
    return WorkspaceSpec(bounds, tuple(int(p) for p in points), tuple(float(s) for s in slices), tuple(modes),
                         acceleration, tolerance, t.vector("centre", mid, 3))  # fmt: skip


def _space(data: dict, source: str, base: Parameters) -> DesignSpace:
    t = _Table(data, f"{source} [study]", ("method", "designs", "levels", "seed", "scale_link_masses", "bounds", "tied"))
    known = tuple(f.name for f in dataclasses.fields(Parameters))
    bounds_data, tied_data = data.get("bounds", {}), data.get("tied", {})
    if not isinstance(bounds_data, dict) or not bounds_data:
        raise StudyError(f"{source}: [study.bounds] must list at least one parameter, e.g. l21 = [0.16, 0.26]")
    bt = _Table(bounds_data, f"{source} [study.bounds]", known)
    bounds = {name: bt.interval(name, None) for name in bounds_data}
    if not isinstance(tied_data, dict):
        raise StudyError(f"{source}: [study.tied] must be a table of name = \"source\"")
    tied = {}
    for name, src in tied_data.items():
        if name not in known or src not in known:
            bad = name if name not in known else src
            raise StudyError(f"{source} [study.tied]: " + unknown_name_message("parameter", str(bad), known))
        if name in bounds:
            raise StudyError(f"{source} [study.tied]: '{name}' is a design variable in [study.bounds]; it cannot be tied too")
        tied[name] = src
    return DesignSpace(bounds, t.choice("method", "lhs", ("lhs", "grid")), t.integer("designs", 16, low=1), t.integer("levels", 3, low=2),
                       t.integer("seed", 1, low=0), base=base, tied=tied, scale_link_masses=t.boolean("scale_link_masses", True))  # fmt: skip


def _optimize(data: dict, source: str, workspace: WorkspaceSpec) -> OptimizeSpec:
    t = _Table(data, f"{source} [optimize]",
               ("objective", "margin", "box_centre", "box_half_width", "box_points", "popsize", "maxiter", "seed", "tol"))  # fmt: skip
    objective = data.get("objective", "peak_tau")
    weights = {objective: 1.0} if isinstance(objective, str) else objective
    if not isinstance(weights, dict) or not weights:
        raise StudyError(f"{source} [optimize]: 'objective' must be a metric name or a table {{metric = weight}}, got {objective!r}")
    for metric, weight in weights.items():
        if metric not in METRICS:
            raise StudyError(f"{source} [optimize] objective: " + unknown_name_message("metric", metric, METRICS))
        if not _is_number(weight):
            raise StudyError(f"{source} [optimize] objective: the weight of '{metric}' must be a finite number, got {weight!r}")
    return OptimizeSpec(
        {m: float(w) for m, w in weights.items()}, t.number("margin", 0.1, low=0.0), t.vector("box_centre", workspace.centre, 3),
        t.vector("box_half_width", (0.0, 0.0, 0.0), 3), t.integer("box_points", 3, low=2), t.integer("popsize", 8, low=2),
        t.integer("maxiter", 20, low=1), t.integer("seed", 1, low=0), t.number("tol", 0.0, low=0.0),
    )  # fmt: skip


def load_study(path: str | Path, data: dict | None = None) -> Study:
    """Read and check a study file; ``data``, when given, is its already parsed TOML (not read again).

    Raises:
        ParameterError: (a StudyError for the study's own tables) naming the
            file, the table, the key and the rule broken.
    """
    path = Path(path)
    data = read_toml(path, "study file") if data is None else dict(data)
    mechanism = data.pop("mechanism", None)
    if mechanism is not None and mechanism != {"template": "rrc_rrs"}:
        # Only the paper's template is read here (its closed form); any other is a template study (_template_spec).
        raise StudyError(f"{path}: [mechanism] of the 2-RRC/1-RRS study must be just template = \"rrc_rrs\" (its "
                         f"parameters go in [parameters]), got {mechanism!r}")  # fmt: skip
    for table, value in data.items():
        if table not in STUDY_TABLES:
            raise StudyError(f"{path}: " + unknown_name_message("table", table, STUDY_TABLES))
        if not isinstance(value, dict):
            raise StudyError(f"{path}: '{table}' must be a table, like [{table}]")
    run_tables = {name: data[name] for name in RUN_TABLES if name in data}
    run = _run_config(run_tables, str(path))
    workspace = _workspace(data.get("workspace", {}), str(path), run)
    space = _space(data["study"], str(path), run.params) if "study" in data else None
    optimize = _optimize(data["optimize"], str(path), workspace) if "optimize" in data else None
    fingerprint = hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]
    return Study(path, run, run_tables, workspace, space, optimize, fingerprint)
