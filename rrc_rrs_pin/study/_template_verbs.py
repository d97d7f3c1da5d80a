"""The verbs of a template study: workspace, sweep, optimize (Pareto), evaluate, robustness.

Each computes and renders first, then writes (the results files of a sweep
and an optimisation, appended as designs finish so that a re-run resumes,
are the one exception).
"""

from __future__ import annotations

import argparse
import io
import json
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..outputs import atomic_write, ensure_directory, write_bytes, write_json
from ._cluster import executor
from ._plots import objectives_figure, png_bytes, task_map_figure
from ._template_spec import TemplateStudy
from ._toml import tables_toml


def _slice_name(coordinate: str, value: float | None) -> str:
    if value is None:
        return "map.png"
    return f"map_{coordinate}_{value:+.4g}.png".replace("+", "p").replace("-", "m")


def template_workspace_verb(study: TemplateStudy, args: argparse.Namespace) -> list[Path]:
    from ._template_workspace import template_workspace

    with executor(args.scheduler, args.workers) as run:
        result = template_workspace(study, run)
    names = study.task.coordinates
    units = {"x": "m", "y": "m", "z": "m", "rx": "rad", "ry": "rad", "rz": "rad"}
    labels = tuple(f"{c} [{units[c]}]" for c in names[:2])
    grid = study.workspace
    from ..closedloop._workspace import grid_axes

    axes = grid_axes(grid.bounds, grid.points)[:2]
    pngs = {}
    path = result.path[:, :2] if result.path is not None else None
    for m, value in zip(result.slices, result.slice_values):
        title = study.template.name + (f", mode {study.mode}" if study.mode else "") + ("" if value is None else f", {names[2]} = {value:g}")
        heading = f"Workspace of frame '{study.task.frame}'; the trajectory in magenta"
        pngs[_slice_name(names[-1], value)] = png_bytes(task_map_figure([m], axes, labels, [title], path, grid.singular_tolerance, heading))
    npz = io.BytesIO()
    np.savez_compressed(npz, **result.arrays(study))
    out = Path(args.out)
    written = [] if args.no_html else _workspace_html(study, result, out, args.view)
    ensure_directory(out)
    written += [write_bytes(out / name, data) for name, data in pngs.items()]
    written.append(write_bytes(out / "grid.npz", npz.getvalue()))
    written.append(write_json(out / "summary.json", result.summary))
    return written


def _workspace_html(study: TemplateStudy, result, out: Path, view: bool) -> list[Path]:
    """workspace.html: the base design at home in the meshcat scene, with the regular poses as a point cloud."""
    from ..viz import MechanismViewer
    from ._cloud import add_clouds, publish, task_cloud_points
    from ._template_design import TemplateProblem

    design = TemplateProblem(study).build({})
    mech = study.template.load(study.base, visuals=True)
    data = mech.create_data()
    pin.framesForwardKinematics(mech.model, data, design.mapper.home)
    anchor = data.oMf[design.kin.frame].translation
    with MechanismViewer(mech.model, mech.visual_model, q=design.mapper.home) as viewer:
        add_clouds(viewer, {study.mode or "workspace": task_cloud_points(result.grid, study.task.coordinates, anchor)})
        return [publish(viewer, out / "workspace.html", view=view, what=f"workspace of {study.template.name}")]


def template_optimize_verb(study: TemplateStudy, args: argparse.Namespace) -> list[Path]:
    from ._pareto import design_config, result_of, run_pareto
    from ._sweep import ResultStore
    from ._template_design import TemplateProblem

    with executor(args.scheduler, args.workers) as run:
        result = run_pareto(study, Path(args.out), run, progress=not args.quiet)
    problem = TemplateProblem(study)
    names = study.space.names
    feasible = {r["id"] for r in result.records
                if r["status"] == "ok" and np.all(problem.feasibility(result_of(r, names, problem.columns)) <= 0)}  # fmt: skip
    png = png_bytes(objectives_figure(result.records, result.pareto, study.optimize.senses, feasible, result.chosen))
    configs = {}
    for record in result.pareto:
        objectives = ", ".join(f"{m} = {record[m]!r}" for m in study.optimize.senses)
        header = (f"Pareto design {record['id']} of {study.path}: {objectives}.\n"
                  f"Re-run it: python -m rrc_rrs_pin.study evaluate --config THIS_FILE --out DIR --workers 0")  # fmt: skip
        configs[f"pareto_{record['id']}.toml"] = tables_toml(design_config(study, record), header)
    out = ensure_directory(args.out)
    jsonl = "".join(json.dumps(r) + "\n" for r in result.pareto)
    csv = ResultStore(out, names, problem.columns).csv_text(result.pareto)
    designs = ensure_directory(out / "designs")
    written = [out / "results.jsonl", out / "results.csv"]
    written.append(atomic_write(out / "pareto.jsonl", lambda h: h.write(jsonl)))
    written.append(atomic_write(out / "pareto.csv", lambda h: h.write(csv)))
    written.append(write_bytes(out / "pareto.png", png))
    written += [atomic_write(designs / name, lambda h, text=text: h.write(text)) for name, text in configs.items()]
    sensitivity = "variable," + ",".join(study.optimize.senses) + "\n" + "".join(
        f"{n}," + ",".join(_sensitivity_cell(result.sensitivity[m][n]) for m in study.optimize.senses) + "\n" for n in names
    )
    written.append(atomic_write(out / "sensitivity.csv", lambda h: h.write(sensitivity)))
    written.append(write_json(out / "summary.json", result.report))
    return written


def template_evaluate_verb(study: TemplateStudy, args: argparse.Namespace) -> list[Path]:
    from ._template_design import TemplateProblem

    problem = TemplateProblem(study)
    problem.check()
    record = problem.evaluate({}).record(0, problem.columns)
    report = {"study": str(study.path), "template": str(study.template.path), "mode": study.mode,
              "parameters": study.base, **{k: v for k, v in record.items() if k != "id"}}  # fmt: skip
    if study.optimize is not None and record["status"] == "ok":
        from ._pareto import result_of

        result = result_of(record, (), problem.columns)
        report["objectives"] = {m: record[m] for m in study.optimize.senses}
        report["feasible"] = bool(np.all(problem.feasibility(result) <= 0))
    out = ensure_directory(args.out)
    return [write_json(out / "design.json", report)]


def template_robustness_verb(study: TemplateStudy, args: argparse.Namespace) -> list[Path]:
    from ._robustness import run_robustness
    from ._sweep import ResultStore
    from ._template_design import TemplateProblem

    with executor(args.scheduler, args.workers) as run:
        result = run_robustness(study, run, progress=not args.quiet)
    problem = TemplateProblem(study)
    csv = ResultStore(Path(args.out), tuple(study.robustness.design), problem.columns).csv_text(result.records)
    out = ensure_directory(args.out)
    return [atomic_write(out / "samples.csv", lambda h: h.write(csv)), write_json(out / "robustness.json", result.report)]


__all__ = ["template_evaluate_verb", "template_optimize_verb", "template_robustness_verb", "template_workspace_verb"]  # fmt: skip


def _sensitivity_cell(value: float | str) -> str:
    """A slope as repr (round-trips), or a grid-counted volume's NOT_DIFFERENTIABLE note as it is."""
    return value if isinstance(value, str) else repr(value)
