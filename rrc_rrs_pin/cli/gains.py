"""PD-gain study: B (Kp, Kd) pairs of computed torque on the periodic screening workload, in one batched rollout.

The controller is computed torque on the *nominal* model, tau = tau_ff(t) +
Kp (theta_d - theta) + Kd (theta_dot_d - theta_dot), with tau_ff from the
inverse dynamics along the trajectory. The simulated plant differs from the
model by its payload: the platform mass is m0 * payload_scale. Without that
mismatch the feed-forward alone would track exactly and every gain pair would
look alike. Each run starts at rest on the trajectory and is integrated by
semi-implicit Euler at dt (``rollout.rollout``), so high Kd / inertia ratios
show the integrator's own stability limit too, as they would on a real
1 kHz controller.

Each run starts at rest, off the trajectory by ``start_error``, so that the
gains must also pull it back: high Kp buys tracking with a torque spike.
Per pair it reports the RMS and the largest actuator tracking error [rad],
and the peak torque [N m]. The best pair has the smallest RMS error among the
runs that completed and kept their peak torque within ``torque_limit``.

    python -m rrc_rrs_pin gains [--config FILE.toml] [--out DIR] [--kp MIN MAX N] [--kd MIN MAX N] ...

writes gains.png (the two maps), gains.csv (one row per pair) and gains.json
(the best pair and the workload), atomically. Errors are one line on stderr
with exit code 2.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
from pathlib import Path

import numpy as np

from .. import closedloop, outputs
from ..closedloop import GainSweep
from ..rrc_rrs import kinematics, reduced
from ..rrc_rrs.config import load_config
from ..errors import ParameterError
from ..rrc_rrs.grid_law import BatchedGridLaw
from ..rrc_rrs.model import Mechanism, rrc_rrs_mechanism
from ..rrc_rrs.rollout import VALUES_PER_STATE, rollout
from ..rrc_rrs.trajectory import PeriodicScreening
from ..rrc_rrs.working_modes import PAPER_MODE, WorkingMode

PROG = "python -m rrc_rrs_pin gains"

DEFAULT_KP = (10.0, 1e5, 16)
"""Kp grid (min [N m/rad], max, count), log-spaced."""

DEFAULT_KD = (0.3, 3000.0, 16)
"""Kd grid (min [N m s/rad], max, count), log-spaced: 16 x 16 = 256 pairs, wide enough to reach Euler's stability limit."""

DEFAULT_START_ERROR = (0.002, 0.002, 0.01)
"""Offset of the start pose from the trajectory's (x_p, z_p, gamma) [m, m, rad]: the error the gains must remove."""

DEFAULT_TORQUE_HEADROOM = closedloop.DEFAULT_TORQUE_HEADROOM
"""Default torque limit of the best pair: this many times the feed-forward's peak torque [-]."""

DEFAULT_PAYLOAD_SCALE = 1.2
"""The plant's platform mass over the model's: a 20 % heavier payload than planned."""

DEFAULT_DT = 1e-3
"""The controller's and integrator's step [s] (1 kHz)."""

log = logging.getLogger(__name__)


def gain_grid(low: float, high: float, count: int, name: str) -> np.ndarray:
    """``count`` log-spaced gains from ``low`` to ``high``.

    Raises:
        ParameterError: unless 0 < low <= high and count >= 1.
    """
    if not (math.isfinite(low) and math.isfinite(high) and 0 < low <= high):
        raise ParameterError(f"{name} range must satisfy 0 < min <= max, got min={low!r}, max={high!r}")
    if int(count) != count or count < 1:
        raise ParameterError(f"{name} count must be an integer >= 1, got {count!r}")
    return np.geomspace(low, high, int(count))


def gain_sweep(
    mech: Mechanism,
    trajectory,
    kp: np.ndarray,
    kd: np.ndarray,
    *,
    dt: float = DEFAULT_DT,
    mode: WorkingMode = PAPER_MODE,
    payload_scale: float = DEFAULT_PAYLOAD_SCALE,
    start_error=DEFAULT_START_ERROR,
    torque_limit: float | None = None,
    max_values: int = closedloop.MAX_VALUES,
) -> GainSweep:
    """Simulate every (Kp, Kd) pair of the grid kp x kd at once and score it.

    Args:
        mech: the nominal mechanism (the controller's model).
        trajectory: the reference motion, e.g. ``PeriodicScreening()``.
        kp, kd: the gain values [N m/rad], [N m s/rad], each 1-D.
        dt: the step [s].
        mode: the working mode.
        payload_scale: the plant's platform mass over the model's (> 0).
        start_error: start pose minus the trajectory's, (x_p, z_p, gamma) [m, m, rad];
            the start rate is the trajectory's.
        torque_limit: peak torque a pair may use to be chosen best [N m]
            (None: :data:`DEFAULT_TORQUE_HEADROOM` times the feed-forward's peak).
        max_values: the most floats the rollout may hold (``closedloop.MAX_VALUES``).

    Raises:
        ParameterError: on bad gains, dt, scale or limit, or a rollout past ``max_values``.
    """
    kp, kd = closedloop.check_gains(kp, kd, torque_limit)
    if not (payload_scale > 0 and math.isfinite(payload_scale)):
        raise ParameterError(f"payload_scale must be a finite number > 0, got {payload_scale!r}")
    start_error = np.asarray(start_error, dtype=float)
    if start_error.shape != (3,) or not np.all(np.isfinite(start_error)):
        raise ParameterError(f"start_error must be 3 finite numbers (x_p [m], z_p [m], gamma [rad]), got {start_error!r}")
    KP, KD = np.meshgrid(kp, kd)  # (nkd, nkp)
    B = KP.size
    law = BatchedGridLaw.computed_torque(mech, trajectory, dt, KP.ravel(), KD.ravel(), mode)
    q0, v0 = kinematics.trajectory_state(mech, trajectory, 0.0, mode)
    x0, xd0 = reduced.reduced_state(mech, q0, v0, mode)
    x0 = x0 + start_error
    if torque_limit is None:
        torque_limit = DEFAULT_TORQUE_HEADROOM * float(np.max(np.abs(law.tables[0])))
    plant = mech.params.replace(m0=mech.params.m0 * payload_scale)
    run = rollout(
        mech, np.tile(x0, (B, 1)), np.tile(xd0, (B, 1)), law,
        dt=dt, duration=trajectory.duration, integrator="euler", mode=mode, params=[plant] * B,
        max_values=max_values,
    )
    theta_d = kinematics.solve_legs(mech.params, trajectory.sample(run.t).pose, mode)[0]  # (N, na)
    workload = {
        "trajectory": type(trajectory).__name__,
        "duration_s": trajectory.duration,
        "dt_s": dt,
        "integrator": "semi-implicit Euler",
        "pairs": B,
        "working_mode": mode.name,
        "payload_scale": payload_scale,
        "start_error": start_error.tolist(),
        "model_m0_kg": mech.params.m0,
        "plant_m0_kg": plant.m0,
        "torque_limit_Nm": torque_limit,
    }
    return closedloop.score_gains(kp, kd, run.theta, theta_d, run.tau, run.completed, torque_limit, workload)


def summary(sweep: GainSweep) -> dict:
    """The JSON summary: the workload, the best pair and its scores."""
    result = {"workload": sweep.workload, "completed_runs": int(sweep.completed.sum()), "best": None}
    if sweep.best is not None:
        kp, kd = sweep.best
        i, j = int(np.argmin(np.abs(sweep.kd - kd))), int(np.argmin(np.abs(sweep.kp - kp)))
        result["best"] = {
            "kp_Nm_per_rad": kp,
            "kd_Nms_per_rad": kd,
            "rms_error_rad": float(sweep.rms_error[i, j]),
            "max_error_rad": float(sweep.max_error[i, j]),
            "peak_torque_Nm": float(sweep.peak_torque[i, j]),
        }
    return result


OUTPUT_FILES = ("gains.png", "gains.csv", "gains.json")


def write_outputs(sweep: GainSweep, out: str | Path) -> list[Path]:
    """Write gains.png, gains.csv and gains.json into ``out`` as one set, all or nothing; return their paths.

    The set is staged and committed by :class:`rrc_rrs_pin.outputs.OutputSet`
    (owner "gains"): a failure anywhere leaves the previous set byte-identical.
    """
    with outputs.OutputSet(out, OUTPUT_FILES, command="gains") as staged:
        _write_files(sweep, staged.staging)
    return staged.destinations()


def _write_files(sweep: GainSweep, folder: Path) -> None:
    """Write the three files into ``folder`` (the staging folder)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.colors import LogNorm
    from matplotlib.figure import Figure

    KP, KD = np.meshgrid(sweep.kp, sweep.kd)
    columns = {
        "kp": KP.ravel(), "kd": KD.ravel(), "completed": sweep.completed.ravel().astype(float),
        "rms_error": sweep.rms_error.ravel(), "max_error": sweep.max_error.ravel(), "peak_torque": sweep.peak_torque.ravel(),
    }

    def write_table(handle):
        # outputs.write_csv refuses NaN; a failed run's scores are NaN by design, with completed = 0.
        handle.write(",".join(columns) + "\n")
        for row in zip(*columns.values()):
            handle.write(",".join(repr(float(value)) for value in row) + "\n")

    outputs.write_json(folder / "gains.json", summary(sweep))  # first: a value JSON cannot hold fails before the rest
    outputs.atomic_write(folder / "gains.csv", write_table)
    figure = Figure(figsize=(11.0, 4.6))
    FigureCanvasAgg(figure)
    maps = (
        (sweep.rms_error, "RMS tracking error θ − θ_d [rad]", "viridis"),
        (sweep.peak_torque, "peak actuator torque [N m]", "plasma"),
    )
    for k, (values, title, cmap) in enumerate(maps):
        ax = figure.add_subplot(1, 2, k + 1)
        finite = values[np.isfinite(values)]
        norm = LogNorm(vmin=finite.min(), vmax=finite.max()) if finite.size and finite.min() > 0 else None
        ax.set_facecolor("0.85")  # failed runs (NaN) show as grey
        mesh = ax.pcolormesh(sweep.kp, sweep.kd, np.ma.masked_invalid(values), cmap=cmap, norm=norm, shading="nearest")
        figure.colorbar(mesh, ax=ax)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("Kp [N m/rad]")
        ax.set_ylabel("Kd [N m s/rad]")
        ax.set_title(title, fontsize=10)
        limit = sweep.workload["torque_limit_Nm"]
        if np.isfinite(sweep.peak_torque).sum() >= 4 and len(sweep.kp) > 1 and len(sweep.kd) > 1:
            # The torque limit's contour: the pairs below-left of it may be chosen.
            ax.contour(sweep.kp, sweep.kd, np.nan_to_num(sweep.peak_torque, nan=np.inf), levels=[limit],
                       colors="white", linestyles="--", linewidths=1.2)
        if sweep.best is not None:
            ax.plot(*sweep.best, marker="*", markersize=14, color="red", markeredgecolor="white", linestyle="none", label="best")
            ax.legend(loc="lower left", fontsize=8)
    w = sweep.workload
    figure.suptitle(
        f"PD gains on {w['trajectory']} ({w['duration_s']:g} s, dt = {w['dt_s'] * 1e3:g} ms, {w['pairs']} pairs, "
        f"payload x{w['payload_scale']:g}); dashed: torque limit {w['torque_limit_Nm']:.3g} N m; grey: run failed",
        fontsize=10,
    )
    figure.tight_layout()
    png = folder / "gains.png"
    with outputs.atomic_open(png, "wb") as handle:
        figure.savefig(handle, format="png", dpi=110, metadata={"Software": None})


DESCRIPTION = (
    "PD-gain study of computed torque: simulate a grid of (Kp, Kd) pairs at once on a heavier-than-modelled "
    "payload, and map the tracking error and peak torque. Writes gains.png, gains.csv and gains.json."
)
EPILOG = "Without --config the workload is the periodic screening motion (rrc_rrs_pin/configs/periodic.toml)."


MAX_PAIR_STEPS = 4_000_000
"""Most (Kp, Kd) pairs x integration steps of one study: 16 x the default's 256 x 2000. The rollout keeps
five (pairs, steps, 3) float arrays, about 100 MB each at this limit; --max-work raises it."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=PROG, description=DESCRIPTION, epilog=EPILOG)
    parser.add_argument("--config", type=Path, metavar="FILE.toml", help="parameters, trajectory and working mode (default: the periodic screening)")
    parser.add_argument("--out", type=Path, default=Path("out") / "gains", metavar="DIR", help="output folder (default: out/gains/)")
    parser.add_argument("--kp", type=float, nargs=3, default=DEFAULT_KP, metavar=("MIN", "MAX", "N"), help="log-spaced Kp grid [N m/rad] (default: 10 1e5 16)")
    parser.add_argument("--kd", type=float, nargs=3, default=DEFAULT_KD, metavar=("MIN", "MAX", "N"), help="log-spaced Kd grid [N m s/rad] (default: 0.3 3000 16)")
    parser.add_argument("--dt", type=float, default=DEFAULT_DT, metavar="S", help="control and integration step [s] (default: 0.001)")
    parser.add_argument("--payload-scale", type=float, default=DEFAULT_PAYLOAD_SCALE, metavar="S", help="plant platform mass / model's (default: 1.2)")
    parser.add_argument("--torque-limit", type=float, metavar="NM", help="peak torque the best pair may use [N m] (default: 1.5 x the feed-forward's peak)")
    parser.add_argument("--max-work", type=float, default=MAX_PAIR_STEPS, metavar="N",
                        help=f"most pairs x steps to simulate (default: {MAX_PAIR_STEPS:,}); raise it on purpose for a larger study")  # fmt: skip
    return parser


def _grid_count(value: float, name: str) -> int:
    """The N of --kp/--kd: a whole number >= 1 (inf, nan and 2.5 are refused in one line)."""
    if not (math.isfinite(value) and value >= 1 and value == int(value)):
        raise ParameterError(f"{name} N must be a whole number >= 1, got {value!r}")
    return int(value)


def check_arguments(args: argparse.Namespace, trajectory) -> int:
    """Refuse bad option values, and a study too large, before anything is computed; return the step count.

    Raises:
        ParameterError: one line naming the option, its value and the rule.
    """
    from ..closedloop._guards import check_work
    from ..rrc_rrs.config import MIN_SAMPLES_PER_PERIOD

    for name in ("kp", "kd"):
        low, high, count = getattr(args, name)
        _grid_count(count, f"--{name}")
        gain_grid(low, high, 1, f"--{name}")  # the range rule, without building the grid
    for name, value in (("--payload-scale", args.payload_scale), ("--torque-limit", args.torque_limit), ("--max-work", args.max_work)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise ParameterError(f"{name} must be a finite number > 0, got {value!r}")
    finest = trajectory.shortest_period / MIN_SAMPLES_PER_PERIOD
    if not (math.isfinite(args.dt) and 0 < args.dt <= finest):
        raise ParameterError(
            f"--dt must be in (0, {finest:.3g}] s: {MIN_SAMPLES_PER_PERIOD} steps per {trajectory.shortest_period:.3g} s, "
            f"the shortest time scale of the motion; got {args.dt!r}"
        )
    steps = trajectory.duration / args.dt
    check_work(args.kp[2] * args.kd[2] * steps, args.max_work, "the gain study's pairs x steps",
               "use fewer pairs, a larger --dt, or raise --max-work on purpose")  # fmt: skip
    return int(round(steps))


def check_reference_motion(params, trajectory, mode, steps: int) -> None:
    """Refuse a reference motion that meets or crosses a singularity, as ``run`` does.

    Raises:
        SingularMotionError, UnreachablePoseError: naming the kind, the time and the leg.
    """
    from ..rrc_rrs.singularity import MotionTracker
    from ..rrc_rrs.trajectory import sample_times

    t = sample_times(trajectory.duration, steps + 1)
    MotionTracker(params, mode).update(t, trajectory.sample(t).pose)


def _study(args: argparse.Namespace) -> int:
    if args.config is None:
        params, trajectory, mode = load_config(None).params, PeriodicScreening(), PAPER_MODE
    else:
        config = load_config(args.config)
        params, trajectory, mode = config.params, config.trajectory, config.mode
    steps = check_arguments(args, trajectory)
    check_reference_motion(params, trajectory, mode, steps)
    kp = gain_grid(args.kp[0], args.kp[1], int(args.kp[2]), "--kp")
    kd = gain_grid(args.kd[0], args.kd[1], int(args.kd[2]), "--kd")
    # --max-work already bounds pairs x steps, so the rollout's memory follows it rather than refusing on its own.
    values = max(closedloop.MAX_VALUES, kp.size * kd.size * (steps + 1) * VALUES_PER_STATE)
    sweep = gain_sweep(rrc_rrs_mechanism(params), trajectory, kp, kd, dt=args.dt, mode=mode,
                       payload_scale=args.payload_scale, torque_limit=args.torque_limit, max_values=values)  # fmt: skip
    paths = write_outputs(sweep, args.out)
    best = summary(sweep)["best"]
    if best is None:
        print(f"no pair qualified ({int(sweep.completed.sum())} of {sweep.completed.size} runs completed)")
    else:
        print(
            f"best of {sweep.completed.size} pairs: Kp = {best['kp_Nm_per_rad']:.4g} N m/rad, Kd = {best['kd_Nms_per_rad']:.4g} "
            f"N m s/rad: RMS error {best['rms_error_rad']:.3g} rad, max {best['max_error_rad']:.3g} rad, "
            f"peak torque {best['peak_torque_Nm']:.4g} N m"
        )
    for path in paths:
        print(path)
    return 0


def main(argv: list[str] | None = None) -> int:
    from ._lifecycle import run_command

    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s: %(message)s")
    logging.getLogger("rrc_rrs_pin.rrc_rrs.model").setLevel(logging.ERROR)  # the paper's known platform-inertia warning
    return run_command(PROG, lambda: _study(args))


if __name__ == "__main__":
    sys.exit(main())
