"""Dimension optimisation: the reported best design, re-run through ``python -m rrc_rrs_pin.run --config``,
reproduces its objective and constraints; an impossible margin is a one-line error."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rrc_rrs_pin.rrc_rrs.config import load_config
from rrc_rrs_pin.outputs import read_csv
from rrc_rrs_pin.study import SerialExecutor, load_study, pose_margin, run_optimize

ROOT = Path(__file__).resolve().parents[1]

REPRODUCED = 1e-9
"""Relative agreement of the optimiser's figures with the re-run (the acceptance bar)."""

OPTIMIZE = """
[run]
samples = 201
[workspace]
points = [7, 7, 3]
[study]
[study.bounds]
l21 = [0.15, 0.24]
b4 = [0.09, 0.15]
[study.tied]
l31 = "l21"
[optimize]
objective = {{ peak_tau2 = 1.0, energy = 0.5 }}
margin = {margin}
box_half_width = [0.05, 0.06, 0.174533]
box_points = 3
popsize = 3
maxiter = 2
seed = 4
"""


def _cli(*args):
    return subprocess.run([sys.executable, "-m", *args], cwd=ROOT, capture_output=True, text=True, timeout=120)


def _margin_from_run_csv(params, columns):
    """The singularity margin recomputed from run's own trajectory.csv (pose and theta), by the leg geometry."""
    x, z, g = columns["x_p"], columns["z_p"], columns["gamma"]
    theta = np.column_stack([columns[f"theta{i}"] for i in (1, 2, 3)])
    l1 = np.array([params.l11, params.l21, params.l31])
    u = np.column_stack([x + params.b3 - params.b1, params.b4 * np.cos(g) - params.b2, params.b2 - params.b4 * np.cos(g)])
    w = np.column_stack([z, z + params.b4 * np.sin(g), z - params.b4 * np.sin(g)])
    alpha = np.arctan2(w - l1 * np.sin(theta), u - l1 * np.cos(theta))
    knee = np.abs(np.sin(alpha - theta)).min(axis=1)
    a1, a2, a3 = alpha.T
    det = -np.cos(a1) * (np.sin(a2) * np.sin(a3 - g) + np.sin(a3) * np.sin(a2 - g))
    return float(np.min(np.minimum(knee, np.abs(det))))


def test_best_design_rerun_through_run_reproduces_objective_and_constraints(tmp_path):
    """best.toml through `run --config`: peak |tau2| + 0.5 E and the trajectory and box margins agree to 1e-9."""
    config = tmp_path / "opt.toml"
    config.write_text(OPTIMIZE.format(margin=0.2))
    out = tmp_path / "opt"
    done = _cli("rrc_rrs_pin.study", "optimize", "--config", str(config), "--out", str(out), "--workers", "0", "--quiet")
    assert done.returncode == 0, done.stderr
    report = json.loads((out / "best.json").read_text())
    best = report["best"]
    assert best["objective"] == report["optimizer"]["fun"]  # what DE minimised is what is reported
    rerun = _cli("rrc_rrs_pin.run", "--config", str(out / "best.toml"), "--out", str(tmp_path / "run"), "--no-viz", "--quiet")
    assert rerun.returncode == 0, rerun.stderr
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    objective = summary["torque"]["tau2"]["max"] + 0.5 * summary["energy"]["total"]
    assert objective == pytest.approx(best["objective"], rel=REPRODUCED)
    params = load_config(out / "best.toml").params
    margin = _margin_from_run_csv(params, read_csv(tmp_path / "run" / "trajectory.csv"))
    assert margin == pytest.approx(best["metrics"]["margin"], rel=REPRODUCED) and margin >= 0.2
    study = load_study(config)
    box = float(np.min(pose_margin(params, study.optimize.box_poses(), study.run.mode)[0]))
    assert box == pytest.approx(best["metrics"]["box_margin"], rel=REPRODUCED) and box >= 0.2
    assert params.l31 == params.l21 == best["values"]["l21"]


def test_optimum_is_feasible_and_no_worse_than_a_scan(tmp_path):
    """On a 1-variable problem, DE's best design keeps the margins and is within 1 % of the best of a 12-point scan."""
    from rrc_rrs_pin.study import DesignProblem

    config = tmp_path / "opt.toml"
    text = OPTIMIZE.format(margin=0.2).replace("b4 = [0.09, 0.15]\n", "").replace("popsize = 3", "popsize = 6")
    config.write_text(text.replace("maxiter = 2", "maxiter = 8"))
    study = load_study(config)
    result = run_optimize(study, SerialExecutor(), progress=False)
    assert result.best.metrics["margin"] >= 0.2 and result.best.metrics["box_margin"] >= 0.2
    problem = DesignProblem.from_study(study)
    scan = [problem.evaluate({"l21": l}) for l in np.linspace(0.15, 0.24, 12)]
    feasible = [r.objective(study.optimize.weights) for r in scan if min(r.metrics["margin"], r.metrics["box_margin"]) >= 0.2]
    assert feasible and result.objective <= 1.01 * min(feasible)


def test_impossible_margin_is_a_one_line_error(tmp_path, capsys):
    """A margin no design can keep: exit 2, one line that says what to relax, and no output folder."""
    from rrc_rrs_pin.study import main

    config = tmp_path / "opt.toml"
    config.write_text(OPTIMIZE.format(margin=5.0))
    assert main(["optimize", "--config", str(config), "--out", str(tmp_path / "out"), "--workers", "0", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no feasible design" in err and "lower [optimize] margin" in err
    assert not (tmp_path / "out").exists()
