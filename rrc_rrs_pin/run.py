"""Command line: the paper's example end to end, its outputs, and the meshcat animation.

    python -m rrc_rrs_pin.run [--config FILE.toml] [--out DIR] [--no-viz] [--html FILE] ...

Errors in the library (RrcRrsError) become one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from . import analysis, outputs, plots
from .config import load_config
from .errors import RrcRrsError
from .example import ExampleResult, run_example
from .model import Mechanism, load_mechanism

PROG = "python -m rrc_rrs_pin.run"
ANIMATION_FRAME_INTERVAL = 0.02
"""Target time between animation frames [s]: 50 frames per second of motion."""

log = logging.getLogger("rrc_rrs_pin")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description=(
            "Kinematics and dynamics of the 2-RRC/1-RRS parallel manipulator (Liu, Zhang, Meng 2025). "
            "Runs the paper's example, prints its tables, writes trajectory.csv, summary.json and the "
            "figures, then animates the mechanism in meshcat until Ctrl-C."
        ),
        epilog=(
            "A config file has optional [parameters] (the paper's symbols), [trajectory] "
            "(kind = \"cycloid\" or \"periodic\" and their fields) and [run] (working_mode = \"RRR\", "
            "samples or dt) tables; see rrc_rrs_pin/configs/ for examples."
        ),
    )
    parser.add_argument("--config", type=Path, metavar="FILE.toml", help="parameters, trajectory, working mode and sampling (default: the paper's example)")
    parser.add_argument("--out", type=Path, default=Path("out"), metavar="DIR", help="output folder (default: out/)")
    parser.add_argument("--no-viz", action="store_true", help="compute and write the outputs only; no meshcat server")
    parser.add_argument("--html", type=Path, metavar="FILE", help="also write a self-contained HTML of the animation that opens offline")
    parser.add_argument("--speed", type=float, default=1.0, help="playback rate of the live animation (default: 1.0)")
    parser.add_argument("--port", type=int, metavar="N", help="HTTP port of the meshcat page (default: the first free from 7000)")
    parser.add_argument("--quiet", action="store_true", help="print only the output paths and the viewer's URL")
    return parser


def model_summary(mech: Mechanism, result: ExampleResult) -> str:
    """A few lines a stranger can read: the tree, its closures, the mobility and the run."""
    model, config = mech.model, result.config
    closures = ", ".join(f"{c.name} ({c.kind})" for c in mech.closures)
    lines = [
        "2-RRC/1-RRS parallel manipulator",
        f"  tree: nq = {model.nq}, nv = {model.nv}; actuated: {', '.join(mech.actuated)}",
        f"  closures: {closures}: {mech.constraint_rows} rows of rank {result.closure_rank}, "
        f"so mobility {model.nv - result.closure_rank}",
        f"  run: {type(config.trajectory).__name__} over {config.trajectory.duration:g} s, "
        f"{config.samples} samples (dt = {config.dt:g} s), working mode {config.mode.name}, g = {config.params.g:g} m/s^2",
    ]
    if not config.params.platform_inertia_is_physical:
        p = config.params
        lines.append(
            f"  note: platform inertia (Jx, Jy, Jz) = ({p.Jx:g}, {p.Jy:g}, {p.Jz:g}) kg m^2 is not realisable "
            "(Jx + Jy < Jz); only Jx enters, since the platform turns about X only"
        )
    return "\n".join(lines)


def write_outputs(out: Path, result: ExampleResult) -> list[Path]:
    """Write trajectory.csv, summary.json and the figures into ``out``, each atomically."""
    outputs.ensure_directory(out)
    written = [
        outputs.write_csv(out / "trajectory.csv", result.columns()),
        outputs.write_json(out / "summary.json", result.summary),
    ]
    written += plots.write_all_figures(out, result.samples.t, result.samples.pose, result.theta, result.omega, result.tau, result.inertia)
    return written


def _animation_frames(result: ExampleResult) -> tuple[np.ndarray, float]:
    dt = result.config.dt
    stride = max(1, int(round(ANIMATION_FRAME_INTERVAL / dt)))
    return result.q[::stride], dt * stride


def _platform_path(mech: Mechanism, qs: np.ndarray) -> np.ndarray:
    import pinocchio as pin

    data, frame = mech.create_data(), mech.frame_id("platform")
    points = []
    for q in qs:
        pin.framesForwardKinematics(mech.model, data, q)
        points.append(data.oMf[frame].translation.copy())
    return np.array(points)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="rrc_rrs_pin: %(levelname)s: %(message)s")
    logging.getLogger("rrc_rrs_pin.model").setLevel(logging.ERROR)  # the inertia note is in the summary
    viewer = None
    try:
        if not (np.isfinite(args.speed) and args.speed > 0):
            raise RrcRrsError(f"--speed must be > 0, got {args.speed}")
        config = load_config(args.config)
        mech = load_mechanism(config.params)
        with tqdm(total=config.samples, desc="inverse dynamics", unit="sample", disable=True if args.quiet else None, leave=False) as bar:
            result = run_example(mech, config, progress=bar.update)
        if not args.quiet:
            print(model_summary(mech, result))
            print()
            print(analysis.format_tables(result.summary))
            print()
        if not args.no_viz or args.html:
            from .viz import MechanismViewer  # the server starts before any file is written: a busy port leaves none

            qs, frame_dt = _animation_frames(result)
            viewer = MechanismViewer(mech.model, mech.visual_model, port=args.port, q=qs[0])
            viewer.draw_path(_platform_path(mech, qs))
            viewer.record_animation(qs, frame_dt)
        for path in write_outputs(args.out, result):
            print(f"wrote {path}")
        if args.html:
            print(f"wrote {viewer.static_html(args.html)}")
        if args.no_viz:
            return 0
        print(f"meshcat: {viewer.url}  (animating at {args.speed:g}x, Ctrl-C to stop)", flush=True)
        viewer.play(qs, frame_dt, speed=args.speed, loop=True)
        print("stopped")
        return 0
    except RrcRrsError as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 0
    finally:
        if viewer is not None:
            viewer.close()


if __name__ == "__main__":
    sys.exit(main())
