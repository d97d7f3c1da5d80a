"""Command line: load any closed-loop mechanism, assemble it, move it, write the motion and animate it.

    rrc-rrs-pin show FILE [CLOSURES] [--root free_flyer] [--start THETA]
                     [--theta CSV | --simulate SECONDS [--hold]] [--dt S]
                     [--out DIR] [--html FILE] [--no-viz] [--skeleton] [--port N] [--host ADDR]

FILE is a URDF (with CLOSURES, a closures TOML or Gepetto's robot.yaml) or
an MJCF. The motion is one of:

- the assembled pose alone (the default): the actuators at ``--start``
  (default 0), a floating base at the identity pose;
- ``--simulate S``: S seconds of passive motion (zero actuator torques) from
  rest at that pose, error-controlled (``closedloop.simulate``), sampled
  every ``--dt``; with ``--hold``, the actuators are PD-held at their start,
  tau = Kp (theta0 - theta) - Kd theta_dot, with gains critically damped at
  :data:`HOLD_FREQUENCY` on the inertia each actuator sees at the start;
- ``--theta CSV``: a given actuator trajectory (columns t, then one per
  actuated joint), assembled sample by sample, each from the previous one.

It writes motion.csv (t and the configuration, one column per coordinate,
named by joint) and summary.json into --out, all or nothing
(:class:`rrc_rrs_pin.outputs.OutputSet`), and animates the motion in meshcat
until Ctrl-C (unless --no-viz), and into a static HTML with --html. A model
without visuals (or any, with --skeleton) is drawn as spheres and capsules (:func:`rrc_rrs_pin.viz.skeleton_visuals`).
Errors, exit codes and the loopback default are those of ``run``
(:mod:`rrc_rrs_pin.cli._lifecycle`).
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from .run import ANIMATION_FRAME_INTERVAL, DEFAULT_HOST, check_page_options, exposure_note, port_in_use

PROG = "rrc-rrs-pin show"

DEFAULT_OUT = "out/show"
DEFAULT_DT = 0.01
"""Sampling step of a simulation and of a single-sample motion's animation [s]."""

HOLD_FREQUENCY = 30.0
"""Natural frequency of the --hold PD loop on each actuator's own inertia [rad/s], critically damped."""

OUTPUT_NAMES = ("motion.csv", "summary.json")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Load a closed-loop mechanism (URDF + closures, robot.yaml, or MJCF), assemble it, "
        "simulate it or follow an actuator trajectory, write motion.csv and summary.json, and animate it in meshcat.",
        epilog="Exit codes: 0 done (Ctrl-C while animating too), 2 bad input, an unreachable or failed motion, "
        "or a failed output (the previous outputs stay), 130 Ctrl-C while computing, 128 + N after signal N.",
    )
    parser.add_argument("file", type=Path, metavar="FILE", help="the URDF tree, or an MJCF (.xml)")
    parser.add_argument("closures", type=Path, nargs="?", metavar="CLOSURES", help="the URDF's closures TOML or robot.yaml")
    parser.add_argument("--root", choices=("fixed", "free_flyer"), help="a URDF's root joint (default fixed)")
    parser.add_argument("--start", metavar="THETA", help="actuator positions of the start, comma separated (default 0 each)")
    motion = parser.add_mutually_exclusive_group()
    motion.add_argument("--theta", type=Path, metavar="CSV", help="actuator trajectory: columns t, then one per actuated joint")
    motion.add_argument("--simulate", type=float, metavar="SECONDS", help="simulate this long from rest (zero torques unless --hold)")
    parser.add_argument("--hold", action="store_true", help=f"with --simulate: PD-hold the actuators at their start ({HOLD_FREQUENCY:g} rad/s, critically damped)")
    parser.add_argument("--dt", type=float, default=DEFAULT_DT, help=f"sampling step of --simulate [s] (default {DEFAULT_DT:g})")
    parser.add_argument("--out", default=DEFAULT_OUT, metavar="DIR", help=f"output folder (default {DEFAULT_OUT}/)")
    parser.add_argument("--html", type=Path, metavar="FILE", help="also write a self-contained HTML of the animation")
    parser.add_argument("--no-viz", action="store_true", help="write the outputs only; no live meshcat page")
    parser.add_argument("--skeleton", action="store_true", help="draw spheres and capsules instead of the model's visuals (no mesh files needed)")
    parser.add_argument("--port", type=int, metavar="N", help="HTTP port of the meshcat page (default: the first free from 7000)")
    parser.add_argument("--host", default=DEFAULT_HOST, metavar="ADDR", help=f"address the page listens on (default {DEFAULT_HOST}, this machine only)")
    return parser


def _check_arguments(args) -> None:
    """Refuse bad option values before any work, each with one line."""
    import math

    from ..errors import ParameterError

    if args.hold and args.simulate is None:
        raise ParameterError("--hold needs --simulate SECONDS")
    if args.start and args.theta:
        raise ParameterError("--start and --theta both give the start: the first row of --theta is it")
    if not (math.isfinite(args.dt) and args.dt > 0):
        raise ParameterError(f"--dt must be a finite number > 0, got {args.dt:g}")
    if args.simulate is not None and not (math.isfinite(args.simulate) and args.simulate >= args.dt):
        raise ParameterError(f"--simulate must be at least --dt = {args.dt:g} s, got {args.simulate:g}")
    if not args.out:
        raise ParameterError("--out must name a folder, got ''")
    check_page_options(args)


def _numbers(text: str, count: int, what: str, names) -> "np.ndarray":
    import numpy as np

    from ..errors import ParameterError

    try:
        values = np.array([float(x) for x in text.split(",")])
    except ValueError:
        raise ParameterError(f"{what} must be {count} comma-separated numbers ({', '.join(names)}), got {text!r}") from None
    if values.shape != (count,) or not np.isfinite(values).all():
        raise ParameterError(f"{what} must be {count} finite numbers ({', '.join(names)}), got {text!r}")
    return values


def _read_theta(path: Path, actuated) -> tuple["np.ndarray", "np.ndarray"]:
    """(t (N,), theta (N, na)) from a CSV with columns t, then one per actuated joint."""
    import numpy as np

    from ..errors import ParameterError
    from ..outputs import read_csv

    columns = read_csv(path)
    names = list(columns)
    if names[0] != "t" or len(names) != 1 + len(actuated):
        raise ParameterError(
            f"--theta {path}: columns {', '.join(names)}; expected t and {len(actuated)} actuator columns ({', '.join(actuated)})"
        )
    t = columns["t"]
    if len(t) == 0:
        raise ParameterError(f"--theta {path} has no rows")
    theta = np.column_stack([columns[n] for n in names[1:]])
    if not (np.isfinite(t).all() and np.isfinite(theta).all()):
        raise ParameterError(f"--theta {path} holds non-finite values")
    steps = np.diff(t)
    if len(t) > 1 and not (steps.min() > 0 and np.ptp(steps) <= 1e-9 * max(1.0, abs(t[-1]))):
        raise ParameterError(f"--theta {path}: t must increase in equal steps (the animation's frames), got steps {steps.min():g} to {steps.max():g} s")
    return t, theta


def _assembler(mech):
    """assemble(theta, q_guess, where): the configuration, a floating base held at the identity pose.

    An assembly that fails says ``where`` (which sample, or the start) in its one line.
    """
    import pinocchio as pin

    from .. import closedloop
    from ..errors import ClosureError

    def assemble(theta, guess, where: str):
        try:
            if mech.base_joint is None:
                return closedloop.assemble(mech, theta, guess).q
            return closedloop.assemble_floating(mech, theta, pin.SE3.Identity(), guess).q
        except ClosureError as error:
            names = ", ".join(f"{n} = {x:g}" for n, x in zip(mech.actuated, theta))
            raise ClosureError(f"{where} ({names}) does not assemble: {error}", residual=error.residual, tolerance=error.tolerance) from None

    return assemble


def _follow(mech, t, theta):
    """Assemble every sample of an actuator trajectory, each warm-started from the previous one: (N, nq)."""
    import numpy as np

    assemble, qs, guess = _assembler(mech), [], None
    for k, row in enumerate(theta):
        guess = assemble(row, guess, f"--theta row {k + 1} at t = {t[k]:g} s")
        qs.append(guess)
    return np.array(qs)


def hold_gains(mech, q):
    """(Kp, Kd) per actuator, critically damped at HOLD_FREQUENCY on the diagonal of G^T M G at q."""
    import numpy as np
    import pinocchio as pin

    from .. import closedloop

    data = mech.create_data()
    G = closedloop.velocity_basis(mech, closedloop.closure_jacobian(mech, data, q))
    inertia = np.diag(G.T @ pin.crba(mech.model, data, q) @ G).copy()
    return HOLD_FREQUENCY**2 * inertia, 2.0 * HOLD_FREQUENCY * inertia


def _simulate(mech, q0, args):
    """The simulation and the summary's words for its law."""
    import numpy as np

    from .. import closedloop

    na = len(mech.actuated)
    if args.hold:
        kp, kd = hold_gains(mech, q0)
        theta0 = q0[mech.actuated_q].copy()

        def law(t, q, v):
            return kp * (theta0 - q[mech.actuated_q]) - kd * v[mech.actuated_v]

        described = {"law": "PD hold at the start: tau = Kp (theta0 - theta) - Kd theta_dot", "Kp": kp, "Kd": kd,
                     "hold_frequency_rad_s": HOLD_FREQUENCY}  # fmt: skip
    else:
        def law(t, q, v):
            return np.zeros(na)

        described = {"law": "passive: zero actuator torques"}
    sim = closedloop.simulate(mech, q0, np.zeros(mech.model.nv), law, dt=args.dt, duration=args.simulate)
    described.update(method=sim.method, steps=sim.steps, rejected=sim.rejected)
    return sim, described


def coordinate_names(model) -> list[str]:
    """One name per configuration coordinate: the joint's name, or name_0, name_1, ... for a multi-coordinate joint."""
    names = []
    for j in range(1, model.njoints):
        nq = model.joints[j].nq
        names += [model.names[j]] if nq == 1 else [f"{model.names[j]}_{k}" for k in range(nq)]
    return names


def _motion(mech, args):
    """(t (N,), q (N, nq), a dict for the summary) of the motion the options ask for."""
    import numpy as np

    actuated = mech.actuated
    if args.theta:
        t, theta = _read_theta(args.theta, actuated)
        return t, _follow(mech, t, theta), {"motion": "given actuator trajectory", "theta_file": str(args.theta)}
    if args.start:
        q0 = _assembler(mech)(_numbers(args.start, len(actuated), "--start", actuated), None, "the start")
    else:
        q0 = _assembler(mech)(np.zeros(len(actuated)), None, "the start without --start")
    if args.simulate is None:
        return np.zeros(1), q0[None], {"motion": "assembled pose"}
    sim, described = _simulate(mech, q0, args)
    return sim.t, sim.q, {"motion": "simulation", **described}


def _summary(mech, args, t, qs, described) -> dict:
    import numpy as np

    from .. import closedloop

    data = mech.create_data()
    drift = max(float(np.abs(closedloop.closure_residual(mech, data, q)).max(initial=0.0)) for q in qs)
    return {
        "mechanism": {
            "name": mech.model.name or args.file.stem,
            "file": str(args.file),
            "closures_file": None if args.closures is None else str(args.closures),
            "nq": mech.model.nq,
            "nv": mech.model.nv,
            "actuated": list(mech.actuated),
            "base_joint": mech.base_joint,
            "closures": [{"name": c.name, "kind": c.kind} for c in mech.closures],
        },
        **described,
        "samples": len(t),
        "duration_s": float(t[-1] - t[0]),
        "closure_drift": drift,
    }


def visual_model(mech):
    """The mechanism's own visuals, or spheres and capsules when it has none."""
    from ..viz import skeleton_visuals

    if mech.visual_model is not None and mech.visual_model.ngeoms > 0:
        return mech.visual_model
    return skeleton_visuals(mech.model, [f for pair in mech.frame_pairs for f in pair])


def animation_frames(t, qs, dt):
    """(frames, frame step [s]): every k-th sample, k the nearest to ANIMATION_FRAME_INTERVAL."""
    step = dt if len(t) == 1 else float(t[1] - t[0])
    k = max(1, int(round(ANIMATION_FRAME_INTERVAL / step)))
    return qs[::k], step * k


def _show(args) -> int:
    import numpy as np

    from .. import closedloop
    from ..errors import ParameterError, ViewerError
    from ..outputs import CsvStream, OutputSet, write_json
    from ._lifecycle import ignore_further_interrupts, quiet_interrupts

    _check_arguments(args)
    mech = closedloop.load_mechanism(args.file, args.closures, root=args.root, visuals=not args.skeleton)
    t, qs, described = _motion(mech, args)
    frames, frame_dt = animation_frames(t, qs, args.dt)
    outputs = OutputSet(args.out, OUTPUT_NAMES, command="show", extra=[args.html] if args.html else [])
    viewer = None
    try:
        with outputs as staged:
            with open(staged.path("motion.csv"), "w", encoding="utf-8", newline="\n") as handle:
                CsvStream(handle, ["t", *coordinate_names(mech.model)]).write(np.column_stack([t, qs]))
            write_json(staged.path("summary.json"), _summary(mech, args, t, qs, described))
            if not args.no_viz or args.html:
                from ..viz import MechanismViewer

                try:
                    viewer = MechanismViewer(mech.model, visual_model(mech), port=args.port, host=args.host, q=qs[0])
                except ViewerError as error:
                    if error.port is None:
                        raise
                    raise ParameterError(port_in_use(error.port)) from None
                viewer.record_animation(frames, frame_dt)
                if args.html:
                    viewer.static_html(staged.extra_path(args.html))
        for path in outputs.destinations():
            print(f"wrote {path}")
        if "Kp" in described:
            print(f"hold gains: Kp = {np.round(described['Kp'], 6).tolist()} N m/rad, Kd = {np.round(described['Kd'], 6).tolist()} N m s/rad")
        if args.no_viz:
            return 0
        print(f"meshcat: {viewer.url}  (Ctrl-C to stop){exposure_note(args.host)}", flush=True)
        viewer.play(frames, frame_dt, loop=True)  # returns on Ctrl-C, the normal stop
        ignore_further_interrupts()
        print("stopped", flush=True)
        return 0
    finally:
        if viewer is not None:
            with quiet_interrupts():  # a second Ctrl-C while the server stops must not end in a traceback
                viewer.close()


def main(argv: list[str] | None = None) -> int:
    from ._lifecycle import run_command

    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="rrc_rrs_pin: %(levelname)s: %(message)s")
    return run_command(PROG, lambda: _show(args))


if __name__ == "__main__":
    sys.exit(main())
