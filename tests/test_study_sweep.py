"""Design sweeps: a real LocalCluster equals a serial run, a killed worker loses nothing, an interrupted
sweep resumes, a bad design is recorded and not fatal, and the folder guards its study."""

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rrc_rrs_pin.study import DaskExecutor, SerialExecutor, StudyError, design_points, load_study, run_sweep

ROOT = Path(__file__).resolve().parents[1]

SWEEP = """
[run]
samples = {samples}
[workspace]
points = [7, 7, 3]
[study]
method = "{method}"
designs = {designs}
levels = 2
seed = 3
[study.bounds]
l21 = [{low}, 0.24]
b4 = [0.10, 0.14]
[study.tied]
l31 = "l21"
"""


def _study(tmp_path, name="s.toml", samples=201, method="lhs", designs=6, low=0.16):
    path = tmp_path / name
    path.write_text(SWEEP.format(samples=samples, method=method, designs=designs, low=low))
    return load_study(path)


@pytest.fixture(scope="module")
def cluster():
    """A real LocalCluster of 2 worker processes (one thread each), started and stopped here, as the CLI makes it."""
    from rrc_rrs_pin.study import executor

    with executor(workers=2) as run:
        assert isinstance(run, DaskExecutor) and run.workers == 2
        yield run.client


def _crosses_a_singularity(record) -> bool:
    """A design recorded 'singular' because its motion crosses det Jx = 0 between samples (its margin is 0 there,
    never the small positive sampled minimum)."""
    return (
        record["status"] == "singular"
        and record["error"].startswith("direct singularity of Jx between t = ")
        and record["margin"] == 0.0
    )


def _serial(study, out):
    return run_sweep(study, out, SerialExecutor(), progress=False).records


def test_local_cluster_sweep_equals_serial_evaluation(tmp_path, cluster):
    """Every record from 2 worker processes is identical, float for float, to the same design evaluated in-process."""
    study = _study(tmp_path)
    distributed = run_sweep(study, tmp_path / "dask", DaskExecutor(cluster), progress=False).records
    assert distributed == _serial(study, tmp_path / "serial")
    assert len(distributed) == 6 and all(r["status"] == "ok" or _crosses_a_singularity(r) for r in distributed)
    assert sum(r["status"] == "ok" for r in distributed) >= 4


def test_killed_worker_mid_sweep_loses_no_design(tmp_path, cluster):
    """SIGKILL one worker when the first design arrives: the scheduler re-runs its tasks and every design is saved."""
    study = _study(tmp_path, samples=10001, designs=6)
    pids = cluster.run(os.getpid)
    killed = []

    def kill_one(record):
        if not killed:
            pid = next(iter(pids.values()))
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

    result = run_sweep(study, tmp_path / "dask", DaskExecutor(cluster), progress=False, on_record=kill_one)
    assert killed and killed[0] not in cluster.run(os.getpid).values()
    saved = [json.loads(line) for line in (tmp_path / "dask" / "results.jsonl").read_text().splitlines()]
    assert sorted(r["id"] for r in saved) == list(range(6))
    assert result.records == _serial(study, tmp_path / "serial")


def test_interrupted_sweep_resumes_with_only_the_missing_designs(tmp_path):
    """Stop after 3 designs, tear the last line as a crash would; the re-run evaluates the other 3 and matches a full run."""
    study = _study(tmp_path)
    out = tmp_path / "sweep"

    def stop(record, seen=[]):
        seen.append(record)
        if len(seen) == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(study, out, SerialExecutor(), progress=False, on_record=stop)
    assert len((out / "results.jsonl").read_text().splitlines()) == 3
    with open(out / "results.jsonl", "a") as handle:
        handle.write('{"id": 3, "l21": 0.2')  # half a record, cut by the interruption
    resumed = run_sweep(study, out, SerialExecutor(), progress=False)
    assert resumed.evaluated == 3
    assert resumed.records == _serial(study, tmp_path / "full")
    csv_lines = (out / "results.csv").read_text().splitlines()
    assert len(csv_lines) == 1 + 6 and csv_lines[0].startswith("id,l21,b4,status,")


def test_unreachable_and_invalid_designs_are_recorded_not_fatal(tmp_path):
    """A leg 2 of links 0.02 m and 0.2 m cannot fold close enough for Eq. 30: 'unreachable', leg and time named."""
    from rrc_rrs_pin.study import DesignProblem

    study = _study(tmp_path, method="grid", low=0.02)
    records = _serial(study, tmp_path / "sweep")
    short = [r for r in records if r["l21"] == 0.02]
    assert len(short) == 2 and all(r["status"] == "unreachable" for r in short)
    for r in short:
        assert r["error"].startswith("leg 2 cannot reach") and "inside its inner reach (folded)" in r["error"]
        assert r["margin"] < 0 and r["peak_tau"] is None
    assert all(r["status"] == "ok" or _crosses_a_singularity(r) for r in records if r["l21"] != 0.02)
    invalid = DesignProblem.from_study(study).evaluate({"l21": -0.1, "b4": 0.12})
    assert invalid.status == "invalid" and "'l21' must be > 0" in invalid.error


def test_folder_of_another_study_is_refused(tmp_path):
    """Resuming into a folder that holds another study's results is a one-line StudyError, not a silent mix."""
    out = tmp_path / "sweep"
    run_sweep(_study(tmp_path, designs=1), out, SerialExecutor(), progress=False)
    with pytest.raises(StudyError, match="holds the results of another study"):
        run_sweep(_study(tmp_path, "t.toml", designs=2), out, SerialExecutor(), progress=False)


def test_latin_hypercube_puts_one_design_in_each_stratum(tmp_path):
    """Each variable's n values fall one per 1/n of its range (the Latin property); a grid has levels^d designs."""
    study = _study(tmp_path, designs=10)
    designs = design_points(study.space)
    for name, (low, high) in study.space.bounds.items():
        strata = np.floor((np.array([d[name] for d in designs]) - low) / (high - low) * 10)
        assert sorted(strata) == list(range(10))
    assert len(design_points(_study(tmp_path, "g.toml", method="grid").space)) == 4


def test_cli_sweep_writes_results_summary_and_pareto(tmp_path):
    """The sweep verb, in-process evaluation: exit 0, results for every design, a Pareto front of finished designs."""
    study = _study(tmp_path, designs=4)
    out = tmp_path / "out"
    done = subprocess.run([sys.executable, "-m", "rrc_rrs_pin.study", "sweep", "--config", str(study.path), "--out", str(out),
                           "--workers", "0", "--quiet"], cwd=ROOT, capture_output=True, text=True, timeout=120)  # fmt: skip
    assert done.returncode == 0, done.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["designs"] == 4 and summary["status"]["ok"] == 4 and summary["pareto_front"]
    assert (out / "pareto.png").stat().st_size > 10_000


def test_scheduler_address_runs_the_sweep_on_an_existing_cluster(tmp_path, cluster):
    """--scheduler ADDR: the executor connects to a running scheduler (here the fixture's) and gives the same records."""
    from rrc_rrs_pin.study import executor

    study = _study(tmp_path, designs=3)
    with executor(scheduler=cluster.scheduler.address) as run:
        assert isinstance(run, DaskExecutor) and run.workers == 2
        records = run_sweep(study, tmp_path / "remote", run, progress=False).records
    assert records == _serial(study, tmp_path / "serial")


def test_unreachable_scheduler_is_a_one_line_study_error(monkeypatch):
    """A scheduler that does not answer is a StudyError naming the address, after the connect timeout."""
    from rrc_rrs_pin.study import _cluster, executor

    monkeypatch.setattr(_cluster, "CONNECT_TIMEOUT", 0.5)
    with pytest.raises(StudyError, match=r"cannot connect to the dask scheduler 'tcp://127.0.0.1:1'"):
        with executor(scheduler="tcp://127.0.0.1:1"):
            pass


def test_design_parameters_tie_legs_and_scale_link_masses(tmp_path):
    """l21 = 0.24 (1.2 x the paper's) with l31 tied: m21 = m31 = 1.2 x 0.35 kg, J21 = J31 = 1.2^3 x 1.3e-3 kg m^2."""
    space = _study(tmp_path).space
    p = space.parameters({"l21": 0.24, "b4": 0.11})
    assert (p.l21, p.l31, p.b4) == (0.24, 0.24, 0.11)
    assert p.m21 == pytest.approx(0.42) and p.m31 == pytest.approx(0.42)
    assert p.J21 == pytest.approx(1.3e-3 * 1.728) and p.J31 == pytest.approx(1.3e-3 * 1.728)
    assert (p.m22, p.J22, p.m11) == (0.38, 1.6e-3, 0.35)  # untouched links keep the paper's values


CROSSING = """
[trajectory]
x_start = 0.2
x_travel = 0.1
z_start = 0.24
z_travel = 0.0
gamma_travel = 0.0
[run]
samples = 201
[workspace]
points = [5, 5, 3]
[study]
method = "grid"
levels = 2
[study.bounds]
b4 = [0.11, 0.13]
"""


def test_a_design_whose_motion_crosses_a_singularity_between_samples_is_recorded_singular(tmp_path):
    """The paper's design on a path through det Jx = 0 (near x_p = 0.266 between samples) is 'singular', not a spike."""
    from rrc_rrs_pin.rrc_rrs import kinematics
    from rrc_rrs_pin.rrc_rrs.parameters import Parameters
    from rrc_rrs_pin.study import DesignProblem

    path = tmp_path / "crossing.toml"
    path.write_text(CROSSING)
    problem = DesignProblem.from_study(load_study(path))
    s = problem.samples()
    # Independent evidence of the crossing: det of the closed-form pose Jacobian changes sign along the path.
    det = np.linalg.det(kinematics.pose_jacobian(Parameters(), s.pose[::20]))
    assert np.any(np.sign(det[1:]) != np.sign(det[:-1]))
    result = problem.evaluate({"b4": 0.12})
    assert result.status == "singular"
    assert "direct singularity" in result.error and "peak_tau" not in result.metrics
    assert result.metrics["margin"] == 0.0  # where the motion meets the singularity, not the sampled minimum
