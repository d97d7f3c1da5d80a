"""Benchmark of the generic closed-loop layer, as ratios to bare Pinocchio calls measured in the same run.

Rows, on the paper's 2-RRC/1-RRS and on the five-bar of examples/five_bar:
generic inverse dynamics per sample (closure Jacobian route) over one bare
``pin.rnea``; checked forward dynamics per call over one bare ``pin.lcaba``;
one exact KKT solve over one ``pin.lcaba``; one simulation step over one ``pin.lcaba``.

Then the batched routes along a Motion of N = 2000 samples, on each test
mechanism (tests/models: four-bar, five-bar, delta, ankle leg, RSSR from
robot.yaml) and on the 2-RRC/1-RRS (its closed-form TreeMotion): batched
inverse dynamics per sample over one bare ``pin.rnea`` (acceptance: <= 2x,
and <= 1.5x on the 2-RRC/1-RRS), the same with reactions, the generalized
inertia per sample over one bare ``pin.crba``, and the actuated motion
(assembly, G, a) and trajectory_inverse_dynamics per sample over one ``pin.rnea``.

Run alone: ``PYTHONPATH=. python scripts/bench_closedloop.py``.
"""

from __future__ import annotations

import argparse
import logging
import tempfile
import timeit
from pathlib import Path

import numpy as np
import pinocchio as pin

from rrc_rrs_pin import closedloop
from rrc_rrs_pin.rrc_rrs import dynamics, kinematics
from rrc_rrs_pin.rrc_rrs.model import rrc_rrs_mechanism
from rrc_rrs_pin.rrc_rrs.trajectory import CycloidTrajectory, sample_times
from tests.test_closedloop_mechanisms import CASES as TEST_MECHANISMS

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
    solver = closedloop.DynamicsSolver(mech, calibrate_at=(q, v, tau))  # measures mu once, here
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


def _test_mechanism_motion(name: str, folder: Path, samples: int):
    """A test mechanism and its actuated motion along a smooth trajectory of ``samples`` samples over 2 s."""
    builder, yaml, theta0, guess = TEST_MECHANISMS[name]  # the tests' assembly cases, listed once
    mech = closedloop.load_mechanism(*builder().write(folder, yaml=yaml), visuals=False)
    q_guess = pin.neutral(mech.model)
    for joint, value in guess.items():
        q_guess[mech.joint_index_q(joint)] = value
    t = np.linspace(0.0, 2.0, samples)
    arg = 2.0 * np.pi * t[:, None] + np.linspace(0.0, 1.5, len(theta0))
    theta, theta_dot, theta_ddot = np.asarray(theta0) + 0.08 * np.sin(arg), 0.08 * 2 * np.pi * np.cos(arg), -0.08 * (2 * np.pi) ** 2 * np.sin(arg)
    q0 = closedloop.assemble(mech, theta[0], q_guess).q
    return mech, (theta, theta_dot, theta_ddot, q0)


def batched_rows(name: str, mech, motion, repeats: int, trajectory=None):
    """Batched inverse dynamics, with reactions, and J-hat along ``motion``, per sample, as ratios to bare calls."""
    model, data = mech.model, mech.create_data()
    n = len(motion)
    q, v, a = motion.q[0], motion.v[0], motion.a[0]
    rnea = best_of(lambda: pin.rnea(model, data, q, v, a), repeats, 2000)
    crba = best_of(lambda: pin.crba(model, data, q), repeats, 2000)
    workspace = closedloop.DynamicsWorkspace(mech, 1)
    # The 2-RRC/1-RRS's own entry point: the generic route, with its closed-form reactions for a TreeMotion.
    route = dynamics.driving_torques if isinstance(motion, kinematics.TreeMotion) else closedloop.batched_inverse_dynamics
    inverse = best_of(lambda: route(mech, motion, workspace=workspace), repeats) / n
    reactions = best_of(lambda: route(mech, motion, workspace=workspace, reactions=True), repeats) / n
    inertia = best_of(lambda: closedloop.generalized_inertia(mech, motion, workspace=workspace), repeats) / n
    label = f"{name} (nv = {model.nv}, {motion.internal_modes} internal modes), N = {n}, 1 thread"
    table = [
        (f"{label}: batched inverse dynamics, per sample", inverse, rnea, "rnea"),
        (f"{label}:   ... with min-norm reactions", reactions, rnea, "rnea"),
        (f"{label}: generalized inertia G^T M G, per sample", inertia, crba, "crba"),
    ]
    if trajectory is not None:
        built = best_of(lambda: closedloop.actuated_motion(mech, *trajectory[:3], q_guess=trajectory[3]), 1) / n
        whole = best_of(lambda: closedloop.trajectory_inverse_dynamics(mech, *trajectory), 1) / n
        table += [
            (f"{label}: actuated motion (assembly, G, a), per sample", built, rnea, "rnea"),
            (f"{label}: trajectory_inverse_dynamics, per sample", whole, rnea, "rnea"),
        ]
    return table


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="rounds per timing (default 5)")
    parser.add_argument("--sim-steps", type=int, default=300, help="simulation steps to time (default 300)")
    parser.add_argument("--samples", type=int, default=2000, help="samples N of the batched rows (default 2000)")
    args = parser.parse_args(argv)
    logging.getLogger("rrc_rrs_pin").setLevel(logging.ERROR)
    paper = rrc_rrs_mechanism(visuals=False)
    five_bar = closedloop.load_mechanism(FIVE_BAR / "five_bar.urdf", FIVE_BAR / "five_bar.closures.toml", visuals=False)
    table = rows("2-RRC/1-RRS", paper, *_paper_state(paper), args.repeats, args.sim_steps)
    table += rows("five-bar", five_bar, *_five_bar_state(five_bar), args.repeats, args.sim_steps)
    with tempfile.TemporaryDirectory() as folder:
        for name in TEST_MECHANISMS:
            mech, trajectory = _test_mechanism_motion(name, Path(folder) / name, args.samples)
            motion = closedloop.actuated_motion(mech, *trajectory[:3], q_guess=trajectory[3])
            table += batched_rows(name, mech, motion, args.repeats, trajectory)
    trajectory = CycloidTrajectory()
    closed_form = kinematics.motion(paper, trajectory.sample(sample_times(trajectory.duration, args.samples)))
    table += batched_rows("2-RRC/1-RRS, closed-form motion", paper, closed_form, args.repeats)
    width = max(len(r[0]) for r in table)
    print(f"closed-loop layer; best of {args.repeats} rounds, ratios to bare calls timed in this run")
    for label, seconds, reference, ref_name in table:
        print(f"{label:<{width}}  {seconds * 1e6:9.2f} us  = {seconds / reference:6.2f} x one bare {ref_name}")


if __name__ == "__main__":
    main()
