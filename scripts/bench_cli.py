"""Benchmark of the command line: start-up, the --no-viz example run, and memory per sample.

Rows:
- ``--help`` and the ``--no-viz`` example run, wall and CPU time [s] (best
  of several), the CPU time also as a ratio to a bare ``python -c pass``
  measured in the same run (on a loaded machine the wall time says more
  about the load than about the CLI); the targets are 0.3 s and 1.0 s wall on
  the 2-core reference machine;
- the peak RSS of ``--no-viz`` runs of the paper's trajectory at 2e4 and
  2e5 samples, and the memory per added sample between them, which must stay
  near 0 B: the run streams in chunks (before, it kept about 2.1 kB per sample).

Run it alone with ``PYTHONPATH=. python scripts/bench_cli.py``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _run(args: list[str], cwd: Path) -> tuple[float, int, float]:
    """Run a command; return (wall time [s], peak RSS [bytes], CPU time [s]) of that child alone (wait4)."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    start = time.perf_counter()
    process = subprocess.Popen(args, cwd=cwd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(process.pid, 0)
    wall = time.perf_counter() - start
    process.returncode = os.waitstatus_to_exitcode(status)
    if process.returncode != 0:
        raise SystemExit(f"{' '.join(args)} failed: {process.stderr.read().decode()}")
    return wall, usage.ru_maxrss * 1024, usage.ru_utime + usage.ru_stime  # ru_maxrss is in kB on Linux


def best_wall(args: list[str], cwd: Path, repeats: int) -> tuple[float, float]:
    """Best wall time and best CPU time (user + sys) [s] over ``repeats`` runs."""
    runs = [_run(args, cwd) for _ in range(repeats)]
    return min(r[0] for r in runs), min(r[2] for r in runs)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="runs per wall-time figure (default 5)")
    parser.add_argument("--samples", type=int, nargs=2, default=(20_000, 200_000), metavar=("SMALL", "LARGE"),
                        help="sample counts of the memory rows (default 20000 200000)")  # fmt: skip
    args = parser.parse_args(argv)
    cli = [sys.executable, "-m", "rrc_rrs_pin.run"]
    with tempfile.TemporaryDirectory() as scratch:
        scratch = Path(scratch)
        bare = best_wall([sys.executable, "-c", "pass"], scratch, args.repeats)
        helping = best_wall([*cli, "--help"], scratch, args.repeats)
        example = best_wall([*cli, "--no-viz", "--quiet", "--out", str(scratch / "out")], scratch, max(1, args.repeats // 2 + 1))
        rss = {}
        for n in args.samples:
            config = scratch / f"n{n}.toml"
            config.write_text(f"[run]\nsamples = {n}\n")
            rss[n] = _run([*cli, "--no-viz", "--quiet", "--config", str(config), "--out", str(scratch / f"out{n}")], scratch)
    small, large = args.samples
    per_sample = (rss[large][1] - rss[small][1]) / (large - small)
    load = os.getloadavg()[0]
    print(f"CLI start-up and memory; best of {args.repeats} runs, load average {load:.1f} on {os.cpu_count()} cores")
    print(f"  python -c pass                 wall {bare[0]:6.3f} s, CPU {bare[1]:6.3f} s")
    print(f"  --help                         wall {helping[0]:6.3f} s, CPU {helping[1]:6.3f} s = {helping[1] / bare[1]:5.1f} x python start-up (target <= 0.3 s wall)")
    print(f"  --no-viz example, 2001 samples wall {example[0]:6.3f} s, CPU {example[1]:6.3f} s = {example[1] / bare[1]:5.1f} x python start-up (target <= 1.0 s wall)")
    for n in args.samples:
        wall, peak, _ = rss[n]
        print(f"  --no-viz, {n:>7} samples      {wall:6.2f} s, peak RSS {peak / 2**20:6.1f} MiB")
    print(f"  memory per added sample ({small} -> {large}): {per_sample:+.1f} B/sample (was about 2100 before streaming)")


if __name__ == "__main__":
    main()
