"""Template studies through the command line: the five-bar's Pareto set against quasi-random designs, a Pareto
design's config re-run, the delta's workspace, one-line bad input that writes nothing, and dask on an external
scheduler equal to a LocalCluster and to --workers 0."""

import json
import os
import re
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import qmc

from rrc_rrs_pin.study._pareto import dominates, non_dominated
from rrc_rrs_pin.study._template_design import TemplateProblem
from rrc_rrs_pin.study._template_spec import load_template_study
from rrc_rrs_pin.study._toml import tables_toml

ROOT = Path(__file__).resolve().parents[1]
FIVE_BAR = ROOT / "rrc_rrs_pin" / "configs" / "studies" / "five_bar.toml"
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}

REPRODUCE = 1e-9
"""A Pareto design re-run from its own config: the same numbers, so only rounding could differ (relative) [-]."""


def _small_five_bar(tmp_path: Path, **changes) -> Path:
    """The shipped five-bar study on a coarser grid and a smaller budget, so that a test takes seconds."""
    data = tomllib.loads(FIVE_BAR.read_text())
    data["workspace"]["points"] = [11, 8]
    data["trajectory"]["samples"] = 15
    data["optimize"].update(population=16, generations=10, box_points=2)
    data["study"]["designs"] = 4
    for table, values in changes.items():
        data.setdefault(table, {}).update(values)
    path = tmp_path / "five_bar.toml"
    path.write_text(tables_toml(data))
    return path


def _study(*args, check=True):
    result = subprocess.run([sys.executable, "-m", "rrc_rrs_pin.study", *map(str, args), "--quiet"], cwd=ROOT, env=ENV,
                            capture_output=True, text=True, timeout=600)  # fmt: skip
    if check:
        assert result.returncode == 0, result.stderr
    return result


@pytest.fixture(scope="module")
def pareto_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("pareto")
    config = _small_five_bar(tmp)
    _study("optimize", "--config", config, "--out", tmp / "out", "--workers", "0")
    return config, tmp / "out"


def _objectives(problem, record) -> np.ndarray:
    return np.array([record[m] if s == "min" else -record[m] for m, s in problem.study.optimize.senses.items()])


def test_pareto_set_is_non_dominated_and_no_quasi_random_feasible_design_dominates_it(pareto_run):
    """The Pareto designs are mutually non-dominated, and none of 50 feasible Sobol designs (another seed,
    evaluated in this process) dominates any of them."""
    config, out = pareto_run
    pareto = [json.loads(line) for line in (out / "pareto.jsonl").read_text().splitlines()]
    problem = TemplateProblem(load_template_study(config))
    F = np.array([_objectives(problem, r) for r in pareto])
    assert len(pareto) >= 3
    assert len(non_dominated(F)) == len(F)
    names = problem.study.space.names
    low, high = (np.array([problem.study.space.bounds[n][k] for n in names]) for k in (0, 1))
    sobol = qmc.scale(qmc.Sobol(d=len(names), seed=np.random.default_rng(2024)).random(64), low, high)
    feasible = []
    for x in sobol:
        result = problem.evaluate(dict(zip(names, x)))
        if result.status == "ok" and np.all(problem.feasibility(result) <= 0):
            feasible.append(problem.objectives(result))
        if len(feasible) == 50:
            break
    assert len(feasible) == 50
    beaten = [(i, j) for i, f in enumerate(feasible) for j, p in enumerate(F) if dominates(f, p)]
    assert beaten == []
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["sensitivity"]["d_objective_d_variable"]) == {"peak_tau", "workspace_volume"}
    assert (out / "pareto.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_pareto_designs_config_reruns_to_its_objectives(pareto_run, tmp_path):
    """designs/pareto_<id>.toml through `study evaluate` gives that design's objectives again, to 1e-9."""
    _, out = pareto_run
    record = json.loads((out / "pareto.jsonl").read_text().splitlines()[0])
    _study("evaluate", "--config", out / "designs" / f"pareto_{record['id']}.toml", "--out", tmp_path / "again", "--workers", "0")
    again = json.loads((tmp_path / "again" / "design.json").read_text())
    assert again["status"] == "ok" and again["feasible"]
    for metric in ("peak_tau", "workspace_volume", "margin", "energy"):
        assert again[metric] == pytest.approx(record[metric], rel=REPRODUCE, abs=0)


def test_optimize_resumes_from_its_results(pareto_run, tmp_path):
    """Run again in the same folder: every design asked for is found there, none evaluated again."""
    config, out = pareto_run
    _study("optimize", "--config", config, "--out", out, "--workers", "0")
    assert json.loads((out / "summary.json").read_text())["evaluated_now"] == 0


def test_delta_workspace_and_five_bar_robustness(tmp_path):
    """The delta's 3-coordinate map writes its slices and volumes; a Monte-Carlo of the five-bar reports spreads."""
    data = tomllib.loads((ROOT / "rrc_rrs_pin" / "configs" / "studies" / "delta.toml").read_text())
    data["workspace"]["points"] = [7, 7, 5]
    data["workspace"]["slices"] = [data["task"]["home"][2]]
    config = tmp_path / "delta.toml"
    config.write_text(tables_toml(data))
    _study("workspace", "--config", config, "--out", tmp_path / "ws", "--workers", "0", "--no-html")
    summary = json.loads((tmp_path / "ws" / "summary.json").read_text())
    assert summary["classes"]["regular"] > 0 and 0 < summary["regular_volume"] <= summary["reachable_volume"]
    assert len(list((tmp_path / "ws").glob("map_z_*.png"))) == 1
    five = _small_five_bar(tmp_path, robustness={"samples": 6})
    _study("robustness", "--config", five, "--out", tmp_path / "mc", "--workers", "0")
    report = json.loads((tmp_path / "mc" / "robustness.json").read_text())
    assert report["samples"] == 6 and 0.0 <= report["probability_margin_lost"] <= 1.0
    assert report["spread"]["peak_tau"]["std"] > 0


BAD = {
    "unknown template": ({"mechanism": {"template": "fivebar"}}, r"template = 'fivebar': unknown template 'fivebar'; did you mean 'five_bar'"),
    "parameter out of bounds": ({"mechanism": {"parameters": {"l1": 0.9}}}, r"parameter l1 = 0.9 is outside its bounds \[0.12, 0.4\] m"),
    "objective not a metric": ({"optimize": {"objectives": {"peak_torque": "min"}}}, r"objectives: peak_torque = 'min': unknown metric 'peak_torque'; did you mean 'peak_tau'"),
    "task frame not in the model": ({"task": {"frame": "tip"}}, r"\[task\] frame = 'tip': unknown frame 'tip'"),
    "coordinates not controlled": ({"task": {"coordinates": ["x", "y"], "home": [0.0, 0.0]}}, r"\[task\] coordinates = \['x', 'y'\]: .*do not control coordinate\(s\) y"),
    "held coordinate unknown": ({"task": {"held": {"rw": 0.0}}}, r"\[task\] held: unknown coordinate 'rw'; did you mean 'rz'"),
    "held coordinate moved": ({"task": {"held": {"ry": 0.0}}}, r"\[task\] home = \[.*\]: the base design cannot reach it with held \{'ry': 0.0\}"),
    "empty Pareto set": ({"optimize": {"margin": 0.99, "population": 4, "generations": 1}}, r"\[optimize\]: the Pareto set is empty: none of the 4 designs"),
}  # fmt: skip


SUBPROCESS_CASE = "empty Pareto set"
"""The case run as a real subprocess (the others call the same main() in-process, to keep the tests quick)."""


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, case, capsys):
    """Each bad study is one stderr line naming the file, the key, the value and the limit; no output folder appears."""
    from rrc_rrs_pin.study import main

    changes, message = BAD[case]
    config = _small_five_bar(tmp_path, **changes)
    args = ["optimize", "--config", str(config), "--out", str(tmp_path / "out"), "--workers", "0", "--quiet"]
    if case == SUBPROCESS_CASE:
        result = _study(*args[:-1], check=False)
        code, stderr = result.returncode, result.stderr
    else:
        code, stderr = main(args), capsys.readouterr().err
    assert code == 2, stderr
    assert len(stderr.strip().splitlines()) == 1 and "Traceback" not in stderr
    assert str(config) in stderr
    assert re.search(message, stderr), stderr
    assert not (tmp_path / "out").exists()


def test_external_scheduler_equals_local_cluster_and_serial(tmp_path):
    """A sweep on `dask scheduler` + two `dask worker`s gives records equal, float for float, to a LocalCluster's
    and to --workers 0."""
    config = _small_five_bar(tmp_path)
    file = tmp_path / "scheduler.json"
    dask = Path(sys.executable).parent / "dask"
    procs = [subprocess.Popen([str(dask), "scheduler", "--host", "127.0.0.1", "--port", "0", "--dashboard-address", "127.0.0.1:0",
                               "--scheduler-file", str(file)], env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]  # fmt: skip
    try:
        deadline, address = time.monotonic() + 60, None
        while address is None and time.monotonic() < deadline:  # the file appears before its content
            try:
                address = json.loads(file.read_text())["address"]
            except (OSError, ValueError, KeyError):
                time.sleep(0.2)
        for _ in range(2):
            procs.append(subprocess.Popen([str(dask), "worker", address, "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1"],
                                          env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))  # fmt: skip
        from distributed import Client

        with Client(address, timeout=30) as client:
            client.wait_for_workers(2, timeout=60)
        runs = {}
        for name, extra in (("external", ["--scheduler", address]), ("local", ["--workers", "2"]), ("serial", ["--workers", "0"])):
            _study("sweep", "--config", config, "--out", tmp_path / name, *extra)
            runs[name] = sorted((json.loads(line) for line in (tmp_path / name / "results.jsonl").read_text().splitlines()), key=lambda r: r["id"])
        assert len(runs["serial"]) == 4 and all(r["status"] == "ok" for r in runs["serial"])
        assert runs["external"] == runs["local"] == runs["serial"]
    finally:
        for proc in reversed(procs):
            proc.terminate()
        for proc in procs:
            proc.wait(timeout=30)


SLOPE_AGREEMENT = 1e-2
"""The knee's d peak_tau / d parameter at the table's step against a step 4 times smaller: equal up to the
O(h^2) of a central difference of a smooth figure (relative) [-]."""


def test_sensitivity_table_slopes_and_grid_counts(pareto_run):
    """sensitivity.csv: peak_tau's slopes are central differences (they agree with ones at a 4x smaller step);
    the grid-counted workspace volume, piecewise constant in the parameters, reads "not differentiable (grid
    count)" rather than a 0 slope."""
    import csv
    import math

    from rrc_rrs_pin.study._pareto import SENSITIVITY_STEP

    config, out = pareto_run
    rows = list(csv.DictReader((out / "sensitivity.csv").read_text().splitlines()))
    problem = TemplateProblem(load_template_study(config))
    names = problem.study.space.names
    assert [r["variable"] for r in rows] == list(names)
    assert all(r["workspace_volume"] == "not differentiable (grid count)" for r in rows)
    summary = json.loads((out / "summary.json").read_text())["sensitivity"]
    design = summary["design"]
    checked = 0
    for row in rows:
        name, slope = row["variable"], float(row["peak_tau"])
        low, high = problem.study.space.bounds[name]
        h = SENSITIVITY_STEP * (high - low) / 4
        if not (low + h <= design[name] <= high - h):
            continue  # a one-sided difference at a bound: the smaller step is not the same formula
        plus, minus = (problem.evaluate({**design, name: design[name] + s}) for s in (h, -h))
        assert plus.status == minus.status == "ok"
        finer = (plus.metrics["peak_tau"] - minus.metrics["peak_tau"]) / (2 * h)
        assert math.isfinite(slope) and slope != 0.0
        assert slope == pytest.approx(finer, rel=SLOPE_AGREEMENT)
        checked += 1
    assert checked >= 1
