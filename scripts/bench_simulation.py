"""Benchmark: simulation and inverse dynamics with reactions, as ratios to MuJoCo and to bare Pinocchio calls.

Every figure is measured in this one run (best of several repeats), so the
ratios hold on a noisy, shared machine even when the absolute times do not.

Rows (the issue's acceptance in brackets):
1. 20 s at 1 kHz of the paper's example under computed torque + PD
   (GridTorqueLaw, Kp = 400, Kd = 20): the reduced simulator's wall time over
   a MuJoCo mj_step loop running the same law in Python on the MJCF of the
   same parameters [<= 1.0];
2. batched rollouts on the periodic screening, B runs from different starts,
   the same feed-forward + PD: per-run, per-step cost over mujoco.rollout's
   (1 thread, the PD as MuJoCo actuators, the feed-forward as controls) [<= 0.5];
3. inverse dynamics with closure reactions per sample over one bare rnea [<= 3].

The head-to-head timings of each row group are interleaved round by round
(``interleaved``), so that both sides of a ratio meet the same machine load;
rows timed once (the Pinocchio routes, the constrained simulator, the
previous reactions route) are context only.

    PYTHONPATH=. python scripts/bench_simulation.py [--repeats 3] [--batch 256 1024]
"""

from __future__ import annotations

import argparse
import logging
import os
import platform
import time
import timeit

import mujoco
import mujoco.rollout
import numpy as np
import pinocchio as pin

from rrc_rrs_pin.rrc_rrs import dynamics, kinematics, reduced
from tests.oracles import mjcf
from rrc_rrs_pin.rrc_rrs.grid_law import BatchedGridLaw, GridTorqueLaw
from rrc_rrs_pin.rrc_rrs.model import rrc_rrs_mechanism
from rrc_rrs_pin.rrc_rrs.rollout import rollout
from rrc_rrs_pin.rrc_rrs.trajectory import CycloidTrajectory, PeriodicScreening, sample_times

DT = 1e-3
US = 1e6


def best_of(function, repeats: int, number: int = 1) -> float:
    """Best time of one call of ``function`` [s] over ``repeats`` rounds of ``number`` calls."""
    return min(timeit.repeat(function, repeat=repeats, number=number)) / number


def interleaved(functions: dict, repeats: int) -> dict:
    """Best time [s] of each function, timed in turn within every round, so that all meet the same load."""
    best = {name: float("inf") for name in functions}
    for _ in range(repeats):
        for name, function in functions.items():
            start = time.perf_counter()
            function()
            best[name] = min(best[name], time.perf_counter() - start)
    return best


def machine() -> str:
    """The CPU model name and the cores this process may use."""
    name = platform.processor() or "unknown CPU"
    try:
        with open("/proc/cpuinfo") as handle:
            name = next(line.split(":", 1)[1].strip() for line in handle if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return f"{name}, {len(os.sched_getaffinity(0))} cores"


class MuJoCoLoop:
    """mj_step in a Python loop with a Python law, tree joints mapped to MuJoCo's by name."""

    def __init__(self, mech, model):
        self.model, self.data = model, mujoco.MjData(model)
        names = [mech.model.names[j] for j in range(1, mech.model.njoints)]
        self.qadr = np.array([model.joint(n).qposadr[0] for n in names])
        self.vadr = np.array([model.joint(n).dofadr[0] for n in names])
        self.qidx = np.array([mech.joint_index_q(n) for n in names])
        self.vidx = np.array([mech.joint_index_v(n) for n in names])
        # The law reads q and v in the tree's order; MuJoCo's order is the same joint for joint here.
        self.same_order = bool(np.all(self.qadr == self.qidx) and np.all(self.vadr == self.vidx))

    def set_state(self, data, q, v):
        mujoco.mj_resetData(self.model, data)
        data.qpos[self.qadr] = q[self.qidx]
        data.qvel[self.vadr] = v[self.vidx]

    def run(self, q0, v0, law, steps: int) -> None:
        model, data, step = self.model, self.data, mujoco.mj_step
        self.set_state(data, q0, v0)
        assert self.same_order, "the MJCF's joint order differs from the tree's; the loop would need a permutation"
        for k in range(steps):
            data.ctrl[:] = law(k * DT, data.qpos, data.qvel)
            step(model, data)


def single_trajectory(mech, repeats: int) -> list[tuple[str, float, float, str]]:
    trajectory = CycloidTrajectory()
    law = GridTorqueLaw.computed_torque(mech, trajectory, DT)
    q0, v0 = kinematics.trajectory_state(mech, trajectory, 0.0)
    x0, xd0 = reduced.reduced_state(mech, q0, v0)
    steps = int(round(trajectory.duration / DT))
    loop = MuJoCoLoop(mech, mjcf.load_model(mech.params, timestep=DT))

    def reduced_run(**options):
        return lambda: reduced.simulate_reduced(mech, x0, xd0, law, dt=DT, duration=trajectory.duration, **options)

    reduced.simulate_reduced(mech, x0, xd0, law, dt=DT, duration=0.01)  # numba compiles here, not in a timing
    times = interleaved({
        "mj": lambda: loop.run(q0, v0, law, steps),
        "euler": reduced_run(integrator="euler"),
        "euler_python": reduced_run(integrator="euler", compiled=False),
        "rk4": reduced_run(integrator="rk4"),
    }, repeats)
    mj, euler, euler_python, rk4 = times["mj"], times["euler"], times["euler_python"], times["rk4"]
    pin_euler = best_of(reduced_run(integrator="euler", route="pinocchio"), 1)
    short = 500  # the constrained simulator is slow: time 0.5 s of it, per step
    slaw = dynamics.computed_torque(mech, trajectory, DT, duration=short * DT)
    constrained = best_of(lambda: dynamics.simulate(mech, q0, v0, slaw, dt=DT, duration=short * DT), 1) / short * steps

    def bare_steps():
        loop.set_state(loop.data, q0, v0)
        loop.data.ctrl[:] = law(0.0, q0, v0)
        for _ in range(2000):
            mujoco.mj_step(loop.model, loop.data)

    mj_bare = best_of(bare_steps, repeats) / 2000
    label = "20 s at 1 kHz, computed torque + PD"
    return [
        (f"MuJoCo mj_step loop + Python law ({label})", mj, mj, "mj loop"),
        ("reduced, semi-implicit Euler, closed form (numba if installed)", euler, mj, "mj loop"),
        ("reduced, semi-implicit Euler, closed form, pure Python", euler_python, mj, "mj loop"),
        ("reduced, RK4, closed form (numba if installed)", rk4, mj, "mj loop"),
        ("reduced, semi-implicit Euler, crba + rnea", pin_euler, mj, "mj loop"),
        ("constrained simulate (RK4 + projection), from 0.5 s", constrained, mj, "mj loop"),
        ("  mj_step alone (held control), per step", mj_bare, mj / steps, "mj loop step"),
    ]


def batched(mech, batch: int, repeats: int, steps: int) -> list[tuple[str, float, float, str]]:
    trajectory = PeriodicScreening()
    kp, kd = 400.0, 20.0
    rng = np.random.default_rng(0)
    q0, v0 = kinematics.trajectory_state(mech, trajectory, 0.0)
    x0, xd0 = reduced.reduced_state(mech, q0, v0)
    X0 = x0 + rng.normal(size=(batch, 3)) * np.array([0.002, 0.002, 0.005])
    XD0 = np.tile(xd0, (batch, 1))
    duration = steps * DT
    law = BatchedGridLaw.computed_torque(mech, trajectory, DT, np.full(batch, kp), np.full(batch, kd), duration=duration)
    ours_pin = best_of(lambda: rollout(mech, X0, XD0, law, dt=DT, duration=duration, route="pinocchio", threads=1), 1) / (batch * steps)

    # MuJoCo: the same law as actuators, force = ctrl - kp theta - kd theta_dot, ctrl = tau_ff + kp theta_d + kd theta_dot_d.
    model = mjcf.load_model(mech.params, timestep=DT, kp=kp, kd=kd)
    loop = MuJoCoLoop(mech, model)
    data = mujoco.MjData(model)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.zeros((batch, mujoco.mj_stateSize(model, spec)))
    for b in range(batch):
        ik = kinematics.inverse_kinematics(mech, X0[b])
        loop.set_state(data, ik.q, reduced.velocity_map(mech, X0[b]) @ XD0[b])
        mujoco.mj_getState(model, data, state[b], spec)
    single = GridTorqueLaw.computed_torque(mech, trajectory, DT, kp=kp, kd=kd, duration=duration)
    tau_ff, theta_d, theta_dot_d = (table[::2][:steps] for table in single.tables)  # the 1 ms grid points
    control = np.ascontiguousarray(np.broadcast_to(tau_ff + kp * theta_d + kd * theta_dot_d, (batch, steps, 3)))
    datas = [mujoco.MjData(model)]  # one MjData: one thread
    mujoco.rollout.rollout(model, datas, state, control)  # warm-up
    times = interleaved({
        "theirs": lambda: mujoco.rollout.rollout(model, datas, state, control),
        "ours": lambda: rollout(mech, X0, XD0, law, dt=DT, duration=duration),
        "ours_rk4": lambda: rollout(mech, X0, XD0, law, dt=DT, duration=duration, integrator="rk4"),
    }, repeats)
    theirs, ours, ours_rk4 = (times[name] / (batch * steps) for name in ("theirs", "ours", "ours_rk4"))
    return [
        (f"mujoco.rollout, 1 thread, B = {batch}, per run-step", theirs, theirs, "mujoco.rollout"),
        (f"rollout, Euler, closed form, B = {batch}, per run-step", ours, theirs, "mujoco.rollout"),
        (f"rollout, RK4, closed form, B = {batch}, per run-step", ours_rk4, theirs, "mujoco.rollout"),
        (f"rollout, Euler, rneaInParallel, B = {batch}, per run-step", ours_pin, theirs, "mujoco.rollout"),
    ]


def inverse_dynamics(mech, repeats: int) -> list[tuple[str, float, float, str]]:
    trajectory = CycloidTrajectory()
    samples = trajectory.sample(sample_times(trajectory.duration, 20001))  # 20 s at 1 kHz
    n = len(samples)
    motion = kinematics.tree_motion(mech, samples.pose[:1], samples.pose_dot[:1], samples.pose_ddot[:1])
    data = mech.create_data()
    q, v, a = motion.q[0], motion.v[0], motion.a[0]
    def rneas():
        for _ in range(2000):
            pin.rnea(mech.model, data, q, v, a)

    times = interleaved({
        "rnea": rneas,
        "with_reactions": lambda: dynamics.driving_torques(mech, samples, reactions=True, threads=1),
        "torques_only": lambda: dynamics.driving_torques(mech, samples, threads=1),
    }, repeats)
    rnea, with_reactions, torques_only = times["rnea"] / 2000, times["with_reactions"] / n, times["torques_only"] / n
    lean = GridTorqueLaw.computed_torque(mech, trajectory, DT, duration=1.0)
    theta, theta_dot = (0.1, 0.2, 0.3), (0.0, 0.1, 0.2)
    law_call = best_of(lambda: lean.actuators(0.4567, theta, theta_dot), repeats, 20000)
    law_tree = best_of(lambda: lean(0.4567, q, v), repeats, 20000)
    return [
        ("one bare pin.rnea", rnea, rnea, "rnea"),
        ("inverse dynamics + batched reactions, per sample (1 thread)", with_reactions, rnea, "rnea"),
        ("  inverse dynamics alone (driving_torques), per sample", torques_only, rnea, "rnea"),
        ("GridTorqueLaw.actuators(t, theta, theta_dot), per call", law_call, rnea, "rnea"),
        ("GridTorqueLaw(t, q, v), per call", law_tree, rnea, "rnea"),
    ]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=3, help="rounds per timing (default 3)")
    parser.add_argument("--batch", type=int, nargs="+", default=[256, 1024], help="batch sizes B (default 256 1024)")
    parser.add_argument("--batch-steps", type=int, default=500, help="steps of each batched rollout (default 500)")
    args = parser.parse_args(argv)
    logging.getLogger("rrc_rrs_pin").setLevel(logging.ERROR)
    mech = rrc_rrs_mechanism()
    start = time.perf_counter()
    rows = single_trajectory(mech, args.repeats)
    for batch in args.batch:
        rows += batched(mech, batch, args.repeats, args.batch_steps)
    rows += inverse_dynamics(mech, args.repeats)
    try:
        import numba
        compiled = f"numba {numba.__version__}"
    except ImportError:
        compiled = "no numba (pure Python)"
    print(f"machine: {machine()}; MuJoCo {mujoco.__version__}, Pinocchio {pin.__version__}, {compiled}; best of {args.repeats} rounds")
    width = max(len(r[0]) for r in rows)
    for label, seconds, reference, name in rows:
        value = f"{seconds:9.3f} s " if seconds > 0.1 else f"{seconds * US:9.3f} us"
        print(f"{label:<{width}}  {value}  = {seconds / reference:6.3f} x {name}")
    print(f"(benchmark took {time.perf_counter() - start:.0f} s)")


if __name__ == "__main__":
    main()
