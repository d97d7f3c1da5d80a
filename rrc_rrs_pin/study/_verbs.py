"""The built-in verbs: workspace, sweep, optimize. Each computes and renders first, then writes."""

from __future__ import annotations

import argparse
import io
import math
from pathlib import Path

import numpy as np

from ..rrc_rrs.kinematics import inverse_kinematics
from ..rrc_rrs.model import rrc_rrs_mechanism
from ..outputs import atomic_write, ensure_directory, write_json
from ._cli import Verb, register
from ._cluster import executor
from ._evaluate import DesignProblem
from ._optimize import run_optimize
from ._plots import comparison_figure, map_figure, pareto_figure, png_bytes
from ._spec import load_study
from ._sweep import run_sweep
from ._toml import run_config_toml
from ._workspace import workspace_maps


def _write_bytes(path: Path, data: bytes) -> Path:
    return atomic_write(path, lambda handle: handle.write(data), binary=True)


def _slice_name(gamma: float) -> str:
    return f"map_gamma_{math.degrees(gamma):+.1f}deg.png".replace("+", "p").replace("-", "m")


def run_workspace(args: argparse.Namespace) -> list[Path]:
    study = load_study(args.config)
    with executor(args.scheduler, args.workers) as run:
        result = workspace_maps(study, run, progress=not args.quiet)
    pngs = {_slice_name(g): png_bytes(map_figure(result, k)) for k, g in enumerate(study.workspace.slices)}
    npz = io.BytesIO()
    np.savez_compressed(npz, **result.arrays())
    out = Path(args.out)
    written = []
    if not args.no_html:
        from ..viz import MechanismViewer
        from ._cloud import add_workspace_clouds

        mech = rrc_rrs_mechanism(study.run.params)
        centre = inverse_kinematics(mech, study.workspace.centre, study.run.mode).q
        with MechanismViewer(mech.model, mech.visual_model, q=centre) as viewer:
            add_workspace_clouds(viewer, result.grid, study.run.params.b4, visible=study.run.mode.name)
            written.append(viewer.static_html(out / "workspace.html"))
            if args.view:
                print(f"meshcat: {viewer.url}  (workspace of mode {study.run.mode.name}; Ctrl-C to stop)", flush=True)
                try:
                    while True:
                        input()
                except (KeyboardInterrupt, EOFError):
                    pass
    ensure_directory(out)
    written += [_write_bytes(out / name, data) for name, data in pngs.items()]
    written.append(_write_bytes(out / "grid.npz", npz.getvalue()))
    written.append(write_json(out / "summary.json", result.summary))
    return written


def _workspace_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--no-html", action="store_true", help="skip workspace.html (the meshcat point cloud); no meshcat server")
    parser.add_argument("--view", action="store_true", help="keep the live meshcat page of the point cloud open until Ctrl-C")


def run_sweep_verb(args: argparse.Namespace) -> list[Path]:
    study = load_study(args.config)
    study.require("study", "sweep")
    problem = DesignProblem.from_study(study)
    base = problem.evaluate({n: getattr(study.run.params, n) for n in study.space.names}).record(-1)
    with executor(args.scheduler, args.workers) as run:
        result = run_sweep(study, args.out, run, progress=not args.quiet)
    summary = {**result.summary, "base": base, "evaluated_now": result.evaluated}
    png = png_bytes(pareto_figure(result.records, result.summary["pareto_front"], result.summary["pareto_margin"], base))
    out = Path(args.out)
    return [out / "results.jsonl", out / "results.csv", _write_bytes(out / "pareto.png", png), write_json(out / "summary.json", summary)]


def run_optimize_verb(args: argparse.Namespace) -> list[Path]:
    study = load_study(args.config)
    study.require("study", "optimize")
    study.require("optimize", "optimize")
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
        _write_bytes(out / "compare.png", png),
    ]


register(Verb("workspace", "workspace and singularity maps of the base design, per working mode", run_workspace,
              _workspace_arguments, "Maps reachability, singularities, conditioning, gravity torques, J-hat eigenvalues "
              "and the peak torque under an acceleration envelope over a pose grid, per working mode; writes PNG slices "
              "with the trajectory, grid.npz, summary.json and workspace.html (the meshcat point cloud)."))  # fmt: skip
register(Verb("sweep", "evaluate a grid or Latin hypercube of designs on the trajectory", run_sweep_verb,
              description="Evaluates each design of [study] on the trajectory (reachability and margin, peak and RMS "
              "|tau|, energy, peak power, workspace volume, conditioning); appends results.jsonl/results.csv as they "
              "arrive (a re-run resumes), then writes summary.json and pareto.png."))  # fmt: skip
register(Verb("optimize", "minimise an objective over the design space (differential evolution)", run_optimize_verb,
              description="Minimises [optimize] objective subject to the trajectory's and the box's singularity margin "
              "with scipy's differential evolution, the population evaluated on dask; writes best.toml (a run config), "
              "best.json and compare.png (the best design against the base design)."))  # fmt: skip
