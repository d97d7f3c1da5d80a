"""The built-in verbs: workspace, sweep, optimize, evaluate, robustness. Each computes and renders first, then writes.

A study file with a [mechanism] table naming a template (see _template_spec) takes the generic route of
each verb; any other is a 2-RRC/1-RRS study, whose route is its closed form, unchanged.
"""

from __future__ import annotations

import argparse
import io
import math
from pathlib import Path

import numpy as np

from ..rrc_rrs.kinematics import inverse_kinematics
from ..rrc_rrs.model import rrc_rrs_mechanism
from ..outputs import atomic_write, ensure_directory, write_bytes, write_json
from ._cli import Verb, register
from ._cluster import executor
from ._optimize import run_optimize
from ._plots import comparison_figure, map_figure, pareto_figure, png_bytes
from ._spec import load_study
from ._sweep import run_sweep
from ._toml import run_config_toml
from ._workspace import workspace_maps


def _slice_name(gamma: float) -> str:
    return f"map_gamma_{math.degrees(gamma):+.1f}deg.png".replace("+", "p").replace("-", "m")


def _load(path: Path):
    """The study file as a template study (a [mechanism] other than the paper's) or a 2-RRC/1-RRS one."""
    from ..tomlfile import read_toml
    from ._template_spec import is_template_study, load_template_study

    data = read_toml(path, "study file")
    return load_template_study(path, data) if is_template_study(data) else load_study(path, data)


def _is_template(study) -> bool:
    from ._template_spec import TemplateStudy

    return isinstance(study, TemplateStudy)


def run_workspace(args: argparse.Namespace) -> list[Path]:
    study = _load(args.config)
    if _is_template(study):
        from ._template_verbs import template_workspace_verb

        return template_workspace_verb(study, args)
    with executor(args.scheduler, args.workers) as run:
        result = workspace_maps(study, run, progress=not args.quiet)
    pngs = {_slice_name(g): png_bytes(map_figure(result, k)) for k, g in enumerate(study.workspace.slices)}
    npz = io.BytesIO()
    np.savez_compressed(npz, **result.arrays())
    out = Path(args.out)
    written = []
    if not args.no_html:
        from ..viz import MechanismViewer
        from ._cloud import add_workspace_clouds, publish

        mech = rrc_rrs_mechanism(study.run.params)
        centre = inverse_kinematics(mech, study.workspace.centre, study.run.mode).q
        with MechanismViewer(mech.model, mech.visual_model, q=centre) as viewer:
            add_workspace_clouds(viewer, result.grid, study.run.params.b4, visible=study.run.mode.name)
            written.append(publish(viewer, out / "workspace.html", view=args.view, what=f"workspace of mode {study.run.mode.name}"))
    ensure_directory(out)
    written += [write_bytes(out / name, data) for name, data in pngs.items()]
    written.append(write_bytes(out / "grid.npz", npz.getvalue()))
    written.append(write_json(out / "summary.json", result.summary))
    return written


def _workspace_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--no-html", action="store_true", help="skip workspace.html (the meshcat point cloud); no meshcat server")
    parser.add_argument("--view", action="store_true", help="keep the live meshcat page of the point cloud open until Ctrl-C")


def run_sweep_verb(args: argparse.Namespace) -> list[Path]:
    study = _load(args.config)
    study.require("study", "sweep")
    from ._sweep import problem_of

    problem = problem_of(study)
    base_values = study.base if _is_template(study) else {n: getattr(study.run.params, n) for n in study.space.names}
    base = problem.evaluate({n: base_values[n] for n in study.space.names}).record(-1, problem.columns)
    with executor(args.scheduler, args.workers) as run:
        result = run_sweep(study, args.out, run, progress=not args.quiet)
    summary = {**result.summary, "base": base, "evaluated_now": result.evaluated}
    png = png_bytes(pareto_figure(result.records, result.summary["pareto_front"], result.summary["pareto_margin"], base))
    out = Path(args.out)
    return [out / "results.jsonl", out / "results.csv", write_bytes(out / "pareto.png", png), write_json(out / "summary.json", summary)]


def run_optimize_verb(args: argparse.Namespace) -> list[Path]:
    study = _load(args.config)
    study.require("study", "optimize")
    study.require("optimize", "optimize")
    if _is_template(study):
        from ._template_verbs import template_optimize_verb

        return template_optimize_verb(study, args)
    with executor(args.scheduler, args.workers) as run:
        result = run_optimize(study, run, progress=not args.quiet)
    header = (f"The best design of {study.path} for {result.report['objective']} = {result.objective!r}\n"
              f"(base design: {result.base_objective!r}); run it with python -m rrc_rrs_pin.run --config best.toml")  # fmt: skip
    toml = run_config_toml(result.config, header)
    png = png_bytes(comparison_figure(result.report))
    out = ensure_directory(args.out)
    return [
        atomic_write(out / "best.toml", lambda h: h.write(toml)),
        write_json(out / "best.json", result.report),
        write_bytes(out / "compare.png", png),
    ]


register(Verb("workspace", "workspace and singularity maps of the base design, per working mode", run_workspace,
              _workspace_arguments, "Maps reachability, singularities, conditioning, gravity torques, J-hat eigenvalues "
              "and the peak torque under an acceleration envelope over a pose grid, per working mode; writes PNG slices "
              "with the trajectory, grid.npz, summary.json and workspace.html (the meshcat point cloud)."))  # fmt: skip
register(Verb("sweep", "evaluate a grid or Latin hypercube of designs on the trajectory", run_sweep_verb,
              description="Evaluates each design of [study] on the trajectory (reachability and margin, peak and RMS "
              "|tau|, energy, peak power, workspace volume, conditioning); appends results.jsonl/results.csv as they "
              "arrive (a re-run resumes), then writes summary.json and pareto.png."))  # fmt: skip
register(Verb("optimize", "optimise the design space: a weighted objective, or a Pareto set of a template's objectives",
              run_optimize_verb, description="2-RRC/1-RRS: minimises [optimize] objective subject to the trajectory's and "
              "the box's singularity margin with scipy's differential evolution, the population evaluated on dask; writes "
              "best.toml (a run config), best.json and compare.png. Template study: NSGA-II (pymoo) over [optimize] "
              "objectives under the margin, box, torque and linear constraints, each design a dask task (resumable); writes "
              "results.jsonl/csv, pareto.csv/jsonl, pareto.png, designs/pareto_<id>.toml and summary.json with the "
              "sensitivity table."))  # fmt: skip


def _template_only(verb: str):
    def run(args: argparse.Namespace) -> list[Path]:
        from . import _template_verbs
        from ._spec import StudyError

        study = _load(args.config)
        if not _is_template(study):
            raise StudyError(f"{args.config}: '{verb}' studies a template's design: the file needs a [mechanism] table "
                             "(see rrc_rrs_pin/configs/studies/five_bar.toml); for the 2-RRC/1-RRS, use python -m rrc_rrs_pin.run")  # fmt: skip
        return getattr(_template_verbs, f"template_{verb}_verb")(study, args)

    return run


register(Verb("evaluate", "evaluate one design of a template on its trajectory (a Pareto design's config re-runs here)",
              _template_only("evaluate"), description="Evaluates the base design ([mechanism.parameters]) of a template "
              "study: margin along the trajectory and over the box, peak and RMS |tau|, energy, peak power, workspace "
              "volume; writes design.json."))  # fmt: skip
register(Verb("robustness", "Monte-Carlo of one design under manufacturing tolerances", _template_only("robustness"),
              description="Perturbs the [robustness] design's parameters by their tolerances (uniform or normal), "
              "evaluates every sample as a dask task, and writes robustness.json (each figure's spread, the probability "
              "of losing the margin) and samples.csv."))  # fmt: skip
