"""Benchmarks of rrc_rrs_pin, as ratios to bare Pinocchio (or MuJoCo) calls measured in the same run.

Every figure is measured in this one run, so the ratios hold on a noisy,
shared machine even when the absolute times do not. Each timing is the best
of several repeats.

Sections (all by default; ``--only NAME ...`` picks some):
- dynamics: the 2-RRC/1-RRS's inverse dynamics, J-hat, the paper's
  Lagrangian and one constrained simulation step (this file);
- kinematics: forward kinematics and the trajectory's motion (bench_kinematics.py);
- closedloop: the generic layer on the 2-RRC/1-RRS and a five-bar (bench_closedloop.py);
- simulation: the reduced simulator and batched rollouts against MuJoCo, and
  inverse dynamics with reactions (bench_simulation.py; needs the test extra);
- cli: ``--help``, the ``--no-viz`` example run and memory per sample (bench_cli.py);
- study: one design evaluation and local dask workers' throughput (bench_study.py;
  needs the study extra).
"""

import argparse
import logging
import subprocess
import sys
import timeit
from pathlib import Path

import pinocchio as pin

from rrc_rrs_pin.rrc_rrs import dynamics, kinematics
from tests.oracles import lagrange
from rrc_rrs_pin.rrc_rrs.model import rrc_rrs_mechanism
from rrc_rrs_pin.rrc_rrs.trajectory import CycloidTrajectory, sample_times


def best_of(function, repeats: int, number: int = 1) -> float:
    """Best time of one call of ``function`` [s] over ``repeats`` rounds of ``number`` calls."""
    return min(timeit.repeat(function, repeat=repeats, number=number)) / number


SECTIONS = ("dynamics", "kinematics", "closedloop", "simulation", "cli", "study")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--only", nargs="+", choices=SECTIONS, default=SECTIONS, metavar="NAME",
                        help=f"sections to run (default: all of {', '.join(SECTIONS)})")
    parser.add_argument("--repeats", type=int, default=5, help="rounds per timing of this file's section (default 5)")
    parser.add_argument("--sim-steps", type=int, default=500, help="simulation steps to time (default 500)")
    args = parser.parse_args()
    logging.getLogger("rrc_rrs_pin").setLevel(logging.ERROR)
    for name in args.only:
        print(f"\n=== {name} ===", flush=True)
        if name == "dynamics":
            dynamics_section(args)
        else:
            # Each sibling script runs with its defaults in a fresh process, so that no section's
            # memory or threads skew another's (the CLI section's peak RSS would otherwise read
            # this process's own, inherited by every child it forks).
            subprocess.run([sys.executable, str(Path(__file__).with_name(f"bench_{name}.py"))], check=True)


def dynamics_section(args: argparse.Namespace) -> None:
    """The 2-RRC/1-RRS's inverse dynamics, J-hat, Lagrangian and simulation step, as ratios."""

    mech = rrc_rrs_mechanism()
    trajectory = CycloidTrajectory()
    samples = trajectory.sample(sample_times(trajectory.duration, 20001))  # 20 s at 1 kHz
    n = len(samples)

    model, data = mech.model, mech.create_data()
    motion = kinematics.tree_motion(mech, samples.pose[:1], samples.pose_dot[:1], samples.pose_ddot[:1])
    q, v, a = motion.q[0], motion.v[0], motion.a[0]
    rnea = best_of(lambda: pin.rnea(model, data, q, v, a), args.repeats, 2000)
    tau0 = dynamics.driving_torques(mech, trajectory.sample([0.0])).tau[0]
    solver = dynamics.DynamicsSolver(mech, calibrate_at=(q, v, tau0))
    lcaba = best_of(lambda: solver.lcaba(q, v, tau0), args.repeats, 2000)
    crba = best_of(lambda: pin.crba(model, data, q), args.repeats, 2000)

    inverse = best_of(lambda: dynamics.driving_torques(mech, samples), args.repeats) / n
    inverse_1 = best_of(lambda: dynamics.driving_torques(mech, samples, threads=1), args.repeats) / n
    inverse_reactions = best_of(lambda: dynamics.driving_torques(mech, trajectory.sample(samples.t[:2000]), reactions=True), 1) / 2000
    inertia = best_of(lambda: dynamics.generalized_inertia(mech, samples.pose), args.repeats) / n
    legs = kinematics.leg_motion(mech.params, samples.pose, samples.pose_dot, samples.pose_ddot)
    paper = best_of(lambda: lagrange.lagrangian_torques(mech.params, samples.pose, legs.theta_dot, legs.theta_ddot), args.repeats) / n
    paper_inertia = best_of(lambda: lagrange.lagrangian_inertia(mech.params, samples.pose), args.repeats) / n

    dt = 1e-3
    duration = args.sim_steps * dt
    law = dynamics.computed_torque(mech, trajectory, dt, duration=duration)
    q0, v0 = kinematics.trajectory_state(mech, trajectory, 0.0)
    step = best_of(lambda: dynamics.simulate(mech, q0, v0, law, dt=dt, duration=duration, method="rk4"), max(1, args.repeats // 2)) / args.sim_steps

    us = 1e6
    print(f"2-RRC/1-RRS, nv = {model.nv}, {mech.constraint_rows} closure rows; best of {args.repeats} rounds")
    print(f"reference calls: rnea {rnea * us:.2f} us, crba {crba * us:.2f} us, lcaba {lcaba * us:.2f} us")
    print()
    # (label, time, reference time, reference name), printed as ratios.
    rows = [(f"inverse dynamics, per sample (20 s at 1 kHz, {dynamics.default_threads()} threads)", inverse, rnea, "rnea")]
    rows += [("inverse dynamics, per sample (1 thread)", inverse_1, rnea, "rnea")]
    rows += [("  ... with min-norm reactions, per sample", inverse_reactions, rnea, "rnea")]
    rows += [("generalized inertia G^T M G, per sample", inertia, crba, "crba")]
    rows += [("paper's Lagrangian torques, per sample", paper, rnea, "rnea")]
    rows += [("paper's Lagrangian J-hat, per sample", paper_inertia, crba, "crba")]
    rows += [("simulation, RK4 + projection, per 1 ms step", step, lcaba, "lcaba")]
    width = max(len(r[0]) for r in rows)
    for label, seconds, reference, name in rows:
        print(f"{label:<{width}}  {seconds * us:9.2f} us  = {seconds / reference:6.2f} x one bare {name}")


if __name__ == "__main__":
    main()
