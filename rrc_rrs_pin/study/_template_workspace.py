"""Workspace and singularity maps of a template's base design: the grid, its slices and the trajectory's margin.

The grid and each PNG slice are flooded from the home pose on the mode's
branch (see :mod:`rrc_rrs_pin.closedloop._workspace`); a slice of a
3-coordinate task holds its last coordinate at one of the [workspace] slices.
Each map is one dask task.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ..closedloop._trajectory import Cycloid
from ..closedloop._workspace import CLASSES, REGULAR, UNREACHABLE, TaskMap, grid_axes, task_map
from ._template_design import TemplateProblem
from ._template_spec import TemplateStudy


@dataclasses.dataclass(frozen=True)
class MapTask:
    """The picklable task that maps one grid of the base design: None (the full grid) or a slice value."""

    __name__ = "map_template_grid"  # the dask task names' prefix

    study: TemplateStudy

    def axes(self, value: float | None) -> list[np.ndarray]:
        grid = self.study.workspace
        axes = grid_axes(grid.bounds, grid.points)
        return axes if value is None else [*axes[:2], np.array([value])]

    def __call__(self, value: float | None) -> TaskMap:
        problem = TemplateProblem(self.study)
        return task_map(problem.build({}).mapper, self.axes(value), self.study.workspace.singular_tolerance)


@dataclasses.dataclass(frozen=True)
class TemplateWorkspace:
    """The maps of the base design and the summary.

    Attributes:
        grid: the map of the full grid.
        slices: the 2-coordinate maps of the PNGs (the grid itself for a 2-coordinate task).
        slice_values: the last coordinate of each slice (None for a 2-coordinate task).
        path: the trajectory's task-space path, shape (N, nx), or None for a joint-space one.
        summary: the summary.json content.
    """

    grid: TaskMap
    slices: list[TaskMap]
    slice_values: list[float | None]
    path: np.ndarray | None
    summary: dict[str, Any]

    def arrays(self, study: TemplateStudy) -> dict[str, np.ndarray]:
        """The grid as named arrays for an NPZ, each reshaped to the grid's shape."""
        grid = study.workspace
        out = {name: axis for name, axis in zip(study.task.coordinates, grid_axes(grid.bounds, grid.points))}
        out["klass"] = self.grid.klass.reshape(grid.points)
        out["conditioning"] = self.grid.conditioning.reshape(grid.points)
        out["theta"] = self.grid.theta.reshape(*grid.points, -1)
        return out


def template_workspace(study: TemplateStudy, executor) -> TemplateWorkspace:
    """Map the base design's grid and slices (one task each) and evaluate it along its trajectory."""
    problem = TemplateProblem(study)
    problem.check()
    grid = study.workspace
    nx = len(study.task.coordinates)
    values: list[float | None] = [None] + (list(grid.slices) if nx == 3 else [])
    maps: list[TaskMap | None] = [None] * len(values)
    for k, m in executor.map_unordered(MapTask(study), values):
        maps[k] = m
    full = maps[0]
    slices = maps[1:] if nx == 3 else ([full] if nx == 2 else [])
    base = problem.evaluate({})
    spec = study.trajectory
    path = None
    if spec.space == "task":
        path = Cycloid(spec.start, spec.end, spec.duration)(np.linspace(0.0, spec.duration, spec.samples))
    reachable = full.klass != UNREACHABLE
    summary = {
        "study": str(study.path),
        "template": str(study.template.path),
        "parameters": study.base,
        "mode": study.mode,
        "task": {"frame": study.task.frame, "coordinates": list(study.task.coordinates), "length": study.task.length},
        "grid": {"bounds": grid.bounds.tolist(), "points": list(grid.points), "box_volume": grid.volume},
        "singular_tolerance": grid.singular_tolerance,
        "classes": full.counts(),
        "class_names": list(CLASSES),
        "regular_volume": float(np.mean(full.klass == REGULAR) * grid.volume),
        "reachable_volume": float(np.mean(reachable) * grid.volume),
        "regular_fraction": float(np.mean(full.klass == REGULAR)),
        "conditioning": {"max": float(np.nanmax(full.conditioning)) if reachable.any() else None,
                         "mean_reachable": float(np.nanmean(full.conditioning)) if reachable.any() else None},  # fmt: skip
        "slices": [{"value": v, "classes": m.counts()} for v, m in zip(values[1:], maps[1:])],
        "trajectory": {"space": spec.space, "status": base.status, "error": base.error,
                       "min_margin": base.metrics.get("margin"), "min_margin_time": base.metrics.get("margin_time")},  # fmt: skip
        "units": {"volume": "m^nx (rad for a rotation coordinate)", "conditioning": "-"},
    }
    return TemplateWorkspace(full, slices, values[1:] if nx == 3 else [None] * len(slices), path, summary)
