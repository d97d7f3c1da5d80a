"""Command line: the paper's example end to end, its outputs, and the meshcat animation.

    python -m rrc_rrs_pin.run [--config FILE.toml] [--out DIR] [--no-viz] [--html FILE] ...

Errors in the library (ClosedLoopError) become one line on stderr and exit code 2.
Ctrl-C while computing exits 130 with nothing written; Ctrl-C while serving
the animation is the normal stop and exits 0. SIGTERM and SIGHUP exit
128 + the signal's number, after removing every temporary file and stopping
the server.

The outputs are one all-or-nothing set (see rrc_rrs_pin.outputs.OutputSet):
they replace the previous set in --out only once every file is complete.

Heavy modules (numpy, pinocchio, matplotlib, meshcat) are imported only once
the arguments are parsed, and matplotlib and meshcat only when needed, so
that ``--help`` and bad arguments answer at once. Once the arguments and the
config are checked, a figure process is forked (rrc_rrs_pin.cli.plots.FigureProcess):
it imports matplotlib while this process imports Pinocchio and computes, then
renders the figures from the series it is sent.
"""

from __future__ import annotations

import argparse
import contextlib
import ipaddress
import logging
import math
import sys
from pathlib import Path

PROG = "python -m rrc_rrs_pin.run"
ANIMATION_FRAME_INTERVAL = 0.02
"""Target time between animation frames [s]: 50 frames per second of motion."""

SPEED_RANGE = (1e-3, 1e3)
"""Accepted --speed factors: slower than 1/1000 or faster than 1000 shows nothing useful."""

DEFAULT_HOST = "127.0.0.1"
"""The meshcat page's address unless --host says otherwise: this machine only."""

FIGURE_BYTES = 2_000_000
"""Room the five figures and the JSON take at most [bytes] (each PNG is about 100 kB)."""

HTML_BYTES = 20_000_000
"""Room a static HTML export takes at most [bytes], for the free-space check."""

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
            "samples or dt) tables; see rrc_rrs_pin/configs/ for examples. A run takes 51 to 2,000,000 "
            "samples, at least 50 per period of its motion. Exit codes: 0 done (Ctrl-C while animating too), "
            "2 bad input, a singular or unreachable motion, or a failed output (the previous outputs stay), "
            "130 Ctrl-C while computing (nothing written), 128 + N after signal N (SIGTERM, SIGHUP)."
        ),
    )
    parser.add_argument("--config", type=Path, metavar="FILE.toml", help="parameters, trajectory, working mode and sampling (default: the paper's example)")
    parser.add_argument("--out", default="out", metavar="DIR", help="output folder (default: out/)")
    parser.add_argument("--no-viz", action="store_true", help="compute and write the outputs only; no meshcat server")
    parser.add_argument("--html", type=Path, metavar="FILE", help="also write a self-contained HTML of the animation that opens offline")
    parser.add_argument("--speed", type=float, default=1.0, help=f"playback rate of the live animation, {SPEED_RANGE[0]:g} to {SPEED_RANGE[1]:g} (default: 1.0)")
    parser.add_argument("--port", type=int, metavar="N", help="HTTP port of the meshcat page (default: the first free from 7000)")
    parser.add_argument("--host", default=DEFAULT_HOST, metavar="ADDR", help=f"address the meshcat page listens on (default: {DEFAULT_HOST}, this machine only; 0.0.0.0 exposes it to the network)")
    parser.add_argument("--quiet", action="store_true", help="print only the output paths and the viewer's URL")
    return parser


def _check_arguments(args: argparse.Namespace) -> None:
    """Refuse bad option values before any work, each with one line."""
    from ..errors import ParameterError

    if not args.out:
        raise ParameterError("--out must name a folder, got ''")
    if not (math.isfinite(args.speed) and SPEED_RANGE[0] <= args.speed <= SPEED_RANGE[1]):
        raise ParameterError(f"--speed must be in [{SPEED_RANGE[0]:g}, {SPEED_RANGE[1]:g}], got {args.speed:g}")
    check_page_options(args)


def check_page_options(args: argparse.Namespace) -> None:
    """Refuse a bad --port, --host or --html, each with one line (``run`` and ``show`` share these options)."""
    from .._checks import listen_address
    from ..errors import ParameterError

    if args.port is not None and not 1 <= args.port <= 65535:
        raise ParameterError(f"--port must be in 1..65535, got {args.port}")
    listen_address(args.host, "--host")
    if args.html is not None and not args.html.name:
        raise ParameterError(f"--html must name a file, got {str(args.html)!r}")


def port_in_use(port: int) -> str:
    """The one line of a --port already taken."""
    return f"--port {port} is already in use; pass another --port, or leave it out to use the first free port"


def exposure_note(host: str) -> str:
    """What the viewer's line adds when the page listens beyond this machine; empty on loopback."""
    return "" if ipaddress.ip_address(host).is_loopback else f"  (listening on {host}: reachable from the network)"


def model_summary(mech, result) -> str:
    """A few lines a stranger can read: the tree, its closures, the mobility and the run."""
    model, config = mech.model, result.config
    closures = ", ".join(f"{c.name} ({c.kind})" for c in mech.closures)
    conditioning = result.summary["conditioning"]
    lines = [
        "2-RRC/1-RRS parallel manipulator",
        f"  tree: nq = {model.nq}, nv = {model.nv}; actuated: {', '.join(mech.actuated)}",
        f"  closures: {closures}: {mech.constraint_rows} rows of rank {result.closure_rank}, "
        f"so mobility {model.nv - result.closure_rank}",
        f"  run: {type(config.trajectory).__name__} over {config.trajectory.duration:g} s, "
        f"{config.samples} samples (dt = {config.dt:g} s), working mode {config.mode.name}, g = {config.params.g:g} m/s^2",
        f"  singularity margin: conditioning index >= {conditioning['min']:.3g} (at t = {conditioning['t']:.4g} s); "
        "no singularity met or crossed",
    ]
    if not config.params.platform_inertia_is_physical:
        p = config.params
        lines.append(
            f"  note: platform inertia (Jx, Jy, Jz) = ({p.Jx:g}, {p.Jy:g}, {p.Jz:g}) kg m^2 is not realisable "
            "(Jx + Jy < Jz); only Jx enters, since the platform turns about X only"
        )
    return "\n".join(lines)


def _output_names() -> list[str]:
    from .plots import FIGURE_FILES

    return ["trajectory.csv", "summary.json", *FIGURE_FILES.values()]


def _platform_path(mech, qs):
    import numpy as np
    import pinocchio as pin

    data, frame = mech.create_data(), mech.frame_id("platform")
    points = []
    for q in qs:
        pin.framesForwardKinematics(mech.model, data, q)
        points.append(data.oMf[frame].translation.copy())
    return np.array(points)


@contextlib.contextmanager
def _progress_bar(samples: int, quiet: bool):
    """Yield the callback that advances the computation's progress bar; with ``quiet``, none (tqdm is not imported)."""
    if quiet:
        yield None
        return
    from tqdm import tqdm

    # disable=None: no bar when stderr is not a terminal
    with tqdm(total=samples, desc="inverse dynamics", unit="sample", disable=None, leave=False) as bar:
        yield bar.update


def _compute_and_write(args, config, mech, staged, viewer, figures):
    """Compute the run and write its outputs into the staging folder; return the result.

    ``figures`` (a :class:`rrc_rrs_pin.cli.plots.FigureProcess`) renders the
    figures while this process prepares the animation.
    """
    from ..rrc_rrs.example import CSV_COLUMNS, run_example
    from ..outputs import CsvStream, write_json

    with _progress_bar(config.samples, args.quiet) as advance:
        with open(staged.path("trajectory.csv"), "w", encoding="utf-8", newline="\n") as handle:
            result = run_example(mech, config, progress=advance, csv=CsvStream(handle, CSV_COLUMNS))
    write_json(staged.path("summary.json"), result.summary)
    series = (result.t, result.pose, result.theta, result.omega, result.tau, result.inertia)
    with figures.writing(staged.staging, *series):
        if viewer is not None:
            frames, frame_dt = _animation_frames(result)
            viewer.display(frames[0])
            viewer.set_camera()
            viewer.draw_path(_platform_path(mech, frames))
            viewer.record_animation(frames, frame_dt)
            if args.html:
                viewer.static_html(staged.extra_path(args.html))
    return result


def _animation_frames(result):
    kept_dt = result.config.dt * result.stride
    step = max(1, int(round(ANIMATION_FRAME_INTERVAL / kept_dt)))
    return result.q[::step], kept_dt * step


def main(argv: list[str] | None = None) -> int:
    from ._lifecycle import StdoutError, Terminated, guard_stdout, ignore_further_interrupts, install_signal_handlers, quiet_interrupts, stdout_exit, terminated_exit

    args = build_parser().parse_args(argv)
    install_signal_handlers()
    guard_stdout()
    logging.basicConfig(level=logging.WARNING, format="rrc_rrs_pin: %(levelname)s: %(message)s")
    logging.getLogger("rrc_rrs_pin.rrc_rrs.model").setLevel(logging.ERROR)  # the inertia note is in the summary
    viewer = None
    stage = "computing"
    try:
        from ..errors import ClosedLoopError, ViewerError

        try:
            _check_arguments(args)
            from ..rrc_rrs.config import load_config
            from .plots import FigureProcess

            config = load_config(args.config)
            # Forked before Pinocchio is imported and before any file is opened: the
            # figure process imports matplotlib while this one computes.
            with FigureProcess() as figures:
                from ..rrc_rrs.example import CSV_BYTES_PER_SAMPLE
                from ..outputs import OutputSet

                outputs = OutputSet(
                    args.out,
                    _output_names(),
                    command="run",
                    extra=[args.html] if args.html else [],
                    needed_bytes=config.samples * CSV_BYTES_PER_SAMPLE + FIGURE_BYTES + (HTML_BYTES if args.html else 0),
                )
                with outputs as staged:
                    from ..rrc_rrs.model import rrc_rrs_mechanism

                    mech = rrc_rrs_mechanism(config.params)
                    if not args.no_viz or args.html:
                        from ..viz import MechanismViewer

                        # The server starts before the computation, so that a busy port costs nothing.
                        viewer = MechanismViewer(mech.model, mech.visual_model, port=args.port, host=args.host)
                    result = _compute_and_write(args, config, mech, staged, viewer, figures)
            stage = "written"
            if not args.quiet:
                from ..rrc_rrs.analysis import format_tables

                print(model_summary(mech, result))
                print()
                print(format_tables(result.summary))
            for path in outputs.destinations():
                print(f"wrote {path}")
            if args.no_viz:
                sys.stdout.flush()  # here, where a closed or full stdout is handled, not at exit
                return 0
            stage = "serving"
            print(f"meshcat: {viewer.url}  (animating at {args.speed:g}x, Ctrl-C to stop){exposure_note(args.host)}", flush=True)
            frames, frame_dt = _animation_frames(result)
            viewer.play(frames, frame_dt, speed=args.speed, loop=True)  # returns on Ctrl-C, the normal stop
            ignore_further_interrupts()
            print("stopped", flush=True)
            return 0
        except ViewerError as error:
            if error.port is not None:
                print(f"{PROG}: error: {port_in_use(error.port)}", file=sys.stderr)
            else:
                print(f"{PROG}: error: {error}", file=sys.stderr)
            return 2
        except ClosedLoopError as error:
            print(f"{PROG}: error: {error}", file=sys.stderr)
            return 2
    except KeyboardInterrupt:
        ignore_further_interrupts()
        if stage == "serving":
            print("stopped")
            return 0
        done = "the outputs were written" if stage == "written" else "nothing was written"
        print(f"{PROG}: interrupted; {done}", file=sys.stderr)
        return 130
    except Terminated as terminated:
        return terminated_exit(PROG, terminated)
    except StdoutError as error:  # the standard output closed or full
        return stdout_exit(PROG, error)
    finally:
        if viewer is not None:
            with quiet_interrupts():  # a second Ctrl-C while the server stops must not end in a traceback
                viewer.close()


if __name__ == "__main__":
    sys.exit(main())
