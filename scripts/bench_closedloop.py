"""Benchmark of the generic closed-loop layer, as ratios to bare Pinocchio calls measured in the same run.

Rows, on the paper's 2-RRC/1-RRS and on the five-bar of examples/five_bar:
generic inverse dynamics per sample (closure Jacobian route) over one bare
``pin.rnea``; checked forward dynamics per call over one bare ``pin.lcaba``;
one exact KKT solve over one ``pin.lcaba``; one simulation step over one ``pin.lcaba``.

Run alone: ``PYTHONPATH=. python scripts/bench_closedloop.py``.
"""

from __future__ import annotations

import argparse
import logging
import timeit
from pathlib import Path

import numpy as np
import pinocchio as pin

from rrc_rrs_pin import closedloop
from rrc_rrs_pin.rrc_rrs import kinematics
from rrc_rrs_pin.rrc_rrs.model import rrc_rrs_mechanism
from rrc_rrs_pin.rrc_rrs.trajectory import CycloidTrajectory

FIVE_BAR = Path(__file__).resolve().parents[1] / "examples" / "five_bar"


def best_of(function, repeats: int, number: int = 1) -> float:
    """Best time of one call of ``function`` [s] over ``repeats`` rounds of ``number`` calls."""
    return min(timeit.repeat(function, repeat=repeats, number=number)) / number


def _paper_state(mech):
    q, v = kinematics.trajectory_state(mech, CycloidTrajectory(), 3.0)
    return q, v


def _five_bar_state(mech):
    guess = pin.neutral(mech.model)
    guess[mech.joint_index_q("left_elbow")], guess[mech.joint_index_q("right_elbow")] = -1.3, 1.3
    q = closedloop.assemble(mech, np.radians([110.0, 70.0]), guess).q
    return q, closedloop.consistent_velocity(mech, mech.create_data(), q, [1.0, -0.5])


def rows(name: str, mech, q, v, repeats: int, steps: int):
    model, data = mech.model, mech.create_data()
    na = len(mech.actuated)
    a = closedloop.consistent_acceleration(mech, data, q, v, np.ones(na))
    tau = closedloop.inverse_dynamics(mech, q, v, a).tau
    rnea = best_of(lambda: pin.rnea(model, data, q, v, a), repeats, 2000)
    bare = mech.create_data()
    pin.computeJointMinimalOrdering(model, bare, mech.constraint_models)
    cdatas, settings, S_T = mech.create_constraint_datas(), pin.ProximalSettings(1e-12, 1e-6, 40), mech.selection.T
    lcaba = best_of(lambda: pin.lcaba(model, bare, q, v, S_T @ tau, mech.constraint_models, cdatas, settings), repeats, 2000)
    n = 200
    Q, V, A = np.tile(q, (n, 1)), np.tile(v, (n, 1)), np.tile(a, (n, 1))
    inverse = best_of(lambda: closedloop.inverse_dynamics(mech, Q, V, A), repeats) / n
    solver = closedloop.DynamicsSolver(mech)
    solver.lcaba(q, v, tau)  # measures mu once
    forward = best_of(lambda: solver.lcaba(q, v, tau), repeats, 2000)
    kkt = best_of(lambda: closedloop.kkt_acceleration(mech, data, q, v, S_T @ tau), repeats, 200)
    zero = np.zeros(na)
    step = best_of(lambda: closedloop.simulate(mech, q, v, lambda t, q, v: zero, dt=1e-3, duration=steps * 1e-3, solver=solver), 1) / steps
    return [
        (f"{name}: generic inverse dynamics, per sample", inverse, rnea, "rnea"),
        (f"{name}: forward dynamics (checked lcaba, mu = {solver.mu:.1e})", forward, lcaba, "lcaba"),
        (f"{name}: exact KKT solve (the fallback)", kkt, lcaba, "lcaba"),
        (f"{name}: simulation, per 1 ms RK4 step", step, lcaba, "lcaba"),
    ]


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="rounds per timing (default 5)")
    parser.add_argument("--sim-steps", type=int, default=300, help="simulation steps to time (default 300)")
    args = parser.parse_args(argv)
    logging.getLogger("rrc_rrs_pin").setLevel(logging.ERROR)
    paper = rrc_rrs_mechanism(visuals=False)
    five_bar = closedloop.load_mechanism(FIVE_BAR / "five_bar.urdf", FIVE_BAR / "five_bar.closures.toml", visuals=False)
    table = rows("2-RRC/1-RRS", paper, *_paper_state(paper), args.repeats, args.sim_steps)
    table += rows("five-bar", five_bar, *_five_bar_state(five_bar), args.repeats, args.sim_steps)
    width = max(len(r[0]) for r in table)
    print(f"closed-loop layer; best of {args.repeats} rounds, ratios to bare calls timed in this run")
    for label, seconds, reference, ref_name in table:
        print(f"{label:<{width}}  {seconds * 1e6:9.2f} us  = {seconds / reference:6.2f} x one bare {ref_name}")


if __name__ == "__main__":
    main()
