"""Benchmark of the design studies, as ratios measured in one run.

    PYTHONPATH=. python scripts/bench_study.py [--designs N]

Rows:
- one design evaluation (2001 samples: margins along the trajectory, the
  workspace volume on the shipped sweep's 21 x 19 x 7 grid, the model build,
  the inverse dynamics, the statistics) / the inverse dynamics of its
  trajectory alone (``dynamics.driving_torques`` on an already built
  mechanism), both in CPU time of this process; the bar is <= 3;
- throughput of a sweep on 2 local worker processes / on 1; the bar is >= 1.7
  when the machine's second core is free (the load average is printed beside it);
- the start-up of a LocalCluster of 2 workers, up to its first evaluation done
  (imports and numba's kernel in every worker), and from it and the
  throughput ratio the crossover, the serial seconds beyond which the cluster
  pays off: S / (1 - t2 / t1), to compare with study._cluster.AUTO_CLUSTER_SECONDS;
- with --end-to-end, each shipped study (rrc_rrs_pin/configs/studies/*.toml)
  through the command line, default executor / --workers 0, in wall time;
  the bar is <= 1 (the default is never slower).
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import tempfile
import time
import timeit
from pathlib import Path

REPEATS = 15


def _study(folder: Path, designs: int):
    from rrc_rrs_pin.study import load_study

    path = folder / "bench.toml"
    path.write_text(
        "[run]\nsamples = 2001\n[workspace]\npoints = [21, 19, 7]\n"
        f"[study]\nmethod = \"lhs\"\ndesigns = {designs}\nseed = 1\n"
        "[study.bounds]\nl21 = [0.17, 0.23]\nb4 = [0.10, 0.14]\n[study.tied]\nl31 = \"l21\"\n"
    )
    return load_study(path)


def _cpu_seconds(function, number: int = 3) -> float:
    """CPU time of one call [s], averaged over ``number`` calls."""
    return timeit.Timer(function, timer=time.process_time).timeit(number) / number


def _sweep_seconds(study, out: Path, workers: int) -> float:
    from rrc_rrs_pin.study import executor as study_executor, run_sweep

    with study_executor(workers=workers) as executor:
        run_sweep(study, out / f"warm{workers}", executor, progress=False)  # imports and first builds in every worker
        start = time.perf_counter()
        run_sweep(study, out / f"timed{workers}", executor, progress=False)
        return time.perf_counter() - start


def _startup_seconds(study) -> float:
    """Wall time from starting a LocalCluster of 2 workers to one evaluation done on each [s]."""
    from rrc_rrs_pin.study import DesignProblem, executor as study_executor

    problem = DesignProblem.from_study(study)
    start = time.perf_counter()
    with study_executor(workers=2) as executor:
        values = {"l21": 0.2, "b4": 0.12}
        executor.map(problem.evaluate, [values, values])
        return time.perf_counter() - start


def _cli_seconds(verb: str, *extra: str) -> float:
    """Wall time of ``python -m rrc_rrs_pin study VERB`` on its shipped config [s]."""
    import subprocess

    config = Path(__file__).resolve().parent.parent / "rrc_rrs_pin" / "configs" / "studies" / f"{verb}.toml"
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        args = [sys.executable, "-m", "rrc_rrs_pin", "study", verb, "--config", str(config), "--out", out, "--quiet", *extra]
        subprocess.run(args + (["--no-html"] if verb == "workspace" else []), check=True, capture_output=True)
        return time.perf_counter() - start


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--designs", type=int, default=96, help="designs of the throughput sweep (default: 96)")
    parser.add_argument("--end-to-end", action="store_true", help="also time each shipped study, default vs --workers 0")
    parser.add_argument("--end-to-end-only", action="store_true", help="time only the shipped studies")
    parser.add_argument("--templates", action="store_true", help="the template designs' rows only (see the end of this file)")
    args = parser.parse_args(argv)
    if args.end_to_end_only:
        return _end_to_end()
    logging.disable(logging.WARNING)
    if args.templates:
        template_rows()
        return 0
    from rrc_rrs_pin.rrc_rrs import dynamics
    from rrc_rrs_pin.rrc_rrs.model import rrc_rrs_mechanism
    from rrc_rrs_pin.study import DesignProblem

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        study = _study(folder, args.designs)
        problem = DesignProblem.from_study(study)
        values = {"l21": 0.2, "b4": 0.12}
        samples = problem.samples()
        mech = rrc_rrs_mechanism(problem.space.parameters(values))
        assert problem.evaluate(values).status == "ok"
        # CPU time of this process, in interleaved rounds, best of each: on a shared machine the wall
        # time of a 40 ms task is mostly other users' time slices, which CPU time does not count.
        t_eval = t_id = float("inf")
        for _ in range(REPEATS):
            t_eval = min(t_eval, _cpu_seconds(lambda: problem.evaluate(values)))
            t_id = min(t_id, _cpu_seconds(lambda: dynamics.driving_torques(mech, samples, threads=1)))
        print(f"one design evaluation (2001 samples) / its inverse dynamics alone: {t_eval / t_id:.2f}  "
              f"({1e3 * t_eval:.1f} ms / {1e3 * t_id:.1f} ms of CPU time; bar <= 3)")  # fmt: skip
        t1 = _sweep_seconds(study, folder, 1)
        t2 = _sweep_seconds(study, folder, 2)
        load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
        print(f"sweep throughput, 2 workers / 1 worker: {t1 / t2:.2f}  ({args.designs} designs: {t1:.2f} s / {t2:.2f} s; "
              f"bar >= 1.7 on a free second core; {os.cpu_count()} cores, load average {load:.1f})")  # fmt: skip
        from rrc_rrs_pin.study._cluster import AUTO_CLUSTER_SECONDS

        startup = _startup_seconds(study)
        crossover = startup / max(1e-9, 1.0 - t2 / t1)
        print(f"LocalCluster start-up to a first evaluation on 2 workers: {startup:.1f} s; crossover "
              f"S / (1 - t2/t1) = {crossover:.0f} s of serial work (the default starts a cluster beyond "
              f"{AUTO_CLUSTER_SECONDS:g} s)")  # fmt: skip
    return _end_to_end() if args.end_to_end else 0


def _end_to_end() -> int:
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    for verb in ("workspace", "sweep", "optimize"):
        default, serial = _cli_seconds(verb), _cli_seconds(verb, "--workers", "0")
        print(f"study {verb} end to end, default / --workers 0: {default / serial:.2f}  "
              f"({default:.1f} s / {serial:.1f} s; bar <= 1; load average {load:.1f})", flush=True)  # fmt: skip
    return 0



# --------------------------------------------------------------------------- template designs (issue 15)
# PYTHONPATH=. python scripts/bench_study.py --templates
# Rows, in CPU time of this process:
# Each row is the best of 3 calls (the evaluation, the map) or of 3 means of 3 (the dynamics), in CPU time,
# which other users' time slices do not count.
# - one generic design evaluation of the shipped five-bar and delta studies (home continuation, the
#   workspace map of the study's grid, the box, the trajectory's assembly and margin, its dynamics)
#   / its trajectory's batched inverse dynamics alone (study._template_design.trajectory_dynamics: the
#   samples' closure Jacobians and bases, then closedloop.batched_inverse_dynamics in the design's
#   DynamicsWorkspace), and the per-sample closedloop.inverse_dynamics beside it; the goal is <= 3.
#   Each study twice: at its shipped trajectory samples (31 and 51: the workspace map of hundreds of poses
#   outweighs the dynamics of so few), and resampled at 2001, the 2-RRC/1-RRS study's sampling;
# - map throughput in poses per second: the generic route (inverse kinematics by assembly, kappa)
#   against the 2-RRC/1-RRS closed form (study._workspace.classify) on the same grid of the paper's design.


def template_rows() -> None:
    import tomllib

    import numpy as np

    from rrc_rrs_pin import closedloop
    from rrc_rrs_pin.closedloop._trajectory import Cycloid, task_motion
    from rrc_rrs_pin.closedloop._workspace import Branch, TaskMapper, grid_axes, task_map
    from rrc_rrs_pin.rrc_rrs.kinematics import inverse_kinematics
    from rrc_rrs_pin.rrc_rrs.model import rrc_rrs_mechanism
    from rrc_rrs_pin.rrc_rrs.parameters import Parameters
    from rrc_rrs_pin.rrc_rrs.working_modes import PAPER_MODE
    from rrc_rrs_pin.study._template_design import TemplateProblem, trajectory_dynamics
    from rrc_rrs_pin.study._template_spec import load_template_study
    from rrc_rrs_pin.study._workspace import classify

    root = Path(__file__).resolve().parents[1] / "rrc_rrs_pin" / "configs" / "studies"
    for name, samples in (("five_bar", None), ("delta", None), ("five_bar", 2001), ("delta", 2001)):
        data = tomllib.loads((root / f"{name}.toml").read_text())
        if samples is not None:
            data["trajectory"]["samples"] = samples
        study = load_template_study(root / f"{name}.toml", data)
        problem = TemplateProblem(study)
        assert problem.evaluate({}).status == "ok"
        design = problem.build({})
        spec = study.trajectory
        t = np.linspace(0.0, spec.duration, spec.samples)
        motion = task_motion(design.kin, Cycloid(spec.start, spec.end, spec.duration), t, design.mapper.home)
        t_eval = min(_cpu_seconds(lambda: problem.evaluate({}), number=1) for _ in range(3))
        t_id = min(_cpu_seconds(lambda: trajectory_dynamics(design.mech, motion.q, motion.v, motion.a, design.workspace), number=3) for _ in range(3))
        t_sample = min(_cpu_seconds(lambda: closedloop.inverse_dynamics(design.mech, motion.q, motion.v, motion.a), number=3) for _ in range(3))
        t_map = min(_cpu_seconds(lambda: problem.workspace_map(design), number=1) for _ in range(3))
        cells = int(np.prod(study.workspace.points))
        print(f"{name}: one design evaluation / its trajectory's batched inverse dynamics ({spec.samples} samples): "
              f"{t_eval / t_id:.1f}  ({1e3 * t_eval:.0f} ms / {1e3 * t_id:.1f} ms of CPU time; goal <= 3; the per-sample "
              f"route {1e3 * t_sample:.1f} ms); of which the workspace map of {cells} poses {1e3 * t_map:.0f} ms")  # fmt: skip
    params = Parameters()
    mech = rrc_rrs_mechanism(params)
    axes = grid_axes([[-0.243, 0.257], [0.063, 0.463], [-0.61, 0.59]], [11, 10, 6])
    home = inverse_kinematics(mech, np.array([0.0, 0.24, 0.0]), PAPER_MODE).q
    knees = {f"leg{i}_knee": float(home[mech.joint_index_q(f"leg{i}_knee")]) for i in (1, 2, 3)}
    mapper = TaskMapper(mech, closedloop.Task("platform", ("x", "z", "rx"), params.b4), home, Branch("RRR", knees))
    generic = task_map(mapper, axes, 0.05)
    t_generic = min(_cpu_seconds(lambda: task_map(mapper, axes, 0.05), number=1) for _ in range(3))
    t_closed = _cpu_seconds(lambda: classify(params, generic.points, PAPER_MODE, 0.05), number=20)
    n = len(generic.points)
    print(f"2-RRC/1-RRS map throughput, {n} poses: generic {n / t_generic:.0f} poses/s, closed form {n / t_closed:.0f} poses/s "
          f"(closed form / generic = {t_generic / t_closed:.0f})")  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())
