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
3. inverse dynamics with closure reactions per sample over one bare rnea [<= 3];
4. on each test mechanism of tests/models (four-bar, five-bar, delta, ankle
   leg, RSSR): the generic reduced simulation (closedloop.simulate_reduced on
   ActuatedCoordinates) per step over a Python mj_step loop of its MuJoCo twin
   under the same FeedForwardPD law [<= 2], and the generic batched rollout,
   B = 256, per run-step over mujoco.rollout on one thread [<= 1]. Both take
   the compiled route of closedloop._compiled (their default); the first
   generic simulation of a fresh install compiles it (about 80 s), so
   the rows take the best of their rounds (--repeats, at least 2).
   The single runs are timed for every fixed-step integrator at 1 ms
   (semi-implicit Euler, midpoint, heun2, rk3, rk4: 1, 2, 2, 3, 4 stage
   evaluations per step), and each row names its accuracy: the actuated
   angles' max error over 1 s against an error-controlled reference
   (scipy's DOP853 at rtol 1e-10, atol 1e-12 on the reduced ODE, one call
   per interval between the law's grid times so that no step crosses the
   kinks of its linear interpolation: tests/test_closedloop_tableaus.py's
   ``error_controlled_reference``), measured in this run from a start
   0.02 rad off the reference so that the PD acts. A summary row per
   mechanism names the cheapest integrator within 1e-6 rad and its ratio
   to the mj loop [the issue's acceptance: <= 2 with the angles within
   1e-6 rad]. The reference costs about 10 s of Python per mechanism.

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
from pathlib import Path

import mujoco
import mujoco.rollout
import numpy as np
import pinocchio as pin

from rrc_rrs_pin import closedloop
from rrc_rrs_pin.rrc_rrs import dynamics, kinematics, reduced
from tests.oracles import mjcf
from rrc_rrs_pin.rrc_rrs.grid_law import BatchedGridLaw, GridTorqueLaw
from rrc_rrs_pin.rrc_rrs.model import rrc_rrs_mechanism
from rrc_rrs_pin.rrc_rrs.rollout import rollout
from rrc_rrs_pin.rrc_rrs.trajectory import CycloidTrajectory, PeriodicScreening, sample_times

DT = 1e-3
US = 1e6

FIXED_STEP = {"semi_implicit_euler": "semi-implicit Euler", "midpoint": "midpoint", "heun2": "heun2", "rk3": "rk3", "rk4": "RK4"}
"""The fixed-step integrators of the generic single runs (simulate_reduced's names) and their row labels."""

ACCURACY_DURATION = 1.0
"""The span of the generic runs' accuracy check against the error-controlled reference [s]."""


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
    constrained = best_of(lambda: dynamics.simulate(mech, q0, v0, slaw, dt=DT, duration=short * DT, method="rk4"), 1) / short * steps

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


def _generic_case(name: str, folder: Path):
    """(spec, mechanism, assembled q) of one test mechanism of tests/models, written to ``folder`` and loaded."""
    from tests.test_closedloop_mechanisms import CASES

    builder, yaml, theta, guess = CASES[name]
    spec = builder()
    mech = closedloop.load_mechanism(*spec.write(folder / name, yaml=yaml), visuals=False)
    q_guess = pin.neutral(mech.model)
    for joint, value in guess.items():
        q_guess[mech.joint_index_q(joint)] = value
    return spec, mech, closedloop.assemble(mech, theta, q_guess).q


def _twin_with_actuators(spec, kp: float, kd: float) -> mujoco.MjModel:
    """The MJCF twin of tests/models with one actuator per actuated joint: force = ctrl - kp qpos - kd qvel (the PD)."""
    motors = "".join(
        f'<general joint="{joint}" gainprm="1" biasprm="0 {-kp!r} {-kd!r}" biastype="affine"/>' for joint in spec.actuated
    )
    xml = spec.mjcf().replace("</mujoco>", f"  <actuator>{motors}</actuator>\n</mujoco>")
    model = mujoco.MjModel.from_xml_string(xml)
    model.opt.timestep = DT
    return model


def generic_mechanisms(repeats: int, steps: int, batch: int, batch_steps: int) -> list[tuple[str, float, float, str]]:
    """Per test mechanism: the generic reduced simulation and rollout against its MuJoCo twin under the same law.

    Each fixed-step integrator of the single runs carries its accuracy (module
    docstring): its actuated angles' max error over ACCURACY_DURATION against
    ``error_controlled_reference``, from a start off the reference.

    The law is FeedForwardPD.tracking of a smooth reference (feed-forward from
    the reduced inverse dynamics, PD at 20 rad/s on the smallest reduced
    inertia). MuJoCo's loop applies it as qfrc_applied from Python (one
    MjData); mujoco.rollout gets the PD as actuators and the feed-forward as
    controls, B runs on one thread.
    """
    import tempfile

    from tests.test_closedloop_reduced import tracking_law
    from tests.test_closedloop_tableaus import ACCURACY_BOUND, error_controlled_reference, off_reference_start
    from tests.models.mujoco_reference import MujocoReference

    rows = []
    folder = Path(tempfile.mkdtemp())
    for name in ("four_bar", "five_bar", "delta", "leg", "rssr_yaml"):
        spec, mech, q0 = _generic_case(name, folder)
        coords = closedloop.ActuatedCoordinates(mech, q0)
        theta0, n = mech.actuator_angles(q0), coords.size
        duration = steps * DT
        law, _ = tracking_law(coords, theta0, max(duration, batch_steps * DT, ACCURACY_DURATION))
        # Accuracy of each fixed-step integrator: compiled runs against the error-controlled reference.
        x0, x_dot0 = off_reference_start(theta0)
        reference = error_controlled_reference(coords, law, x0, x_dot0, DT, ACCURACY_DURATION)
        errors = {}
        for integrator in FIXED_STEP:
            run = closedloop.simulate_reduced(coords, x0, x_dot0, law, dt=DT, duration=ACCURACY_DURATION, integrator=integrator)
            errors[integrator] = float(np.abs(run.x - reference).max())
        twin = MujocoReference(spec, mech.model)
        model, data = twin.model, mujoco.MjData(twin.model)
        twin._set_state(q0, np.zeros(mech.model.nv))
        qpos0 = data.qpos.copy()
        qadr = [int(model.jnt_qposadr[model.joint(j).id]) for j in spec.actuated]
        dofs = twin.actuated_dofs
        model.opt.timestep = DT

        def mj_loop():
            mujoco.mj_resetData(model, data)
            data.qpos[:] = qpos0
            for k in range(steps):
                data.qfrc_applied[dofs] = law.actuators(k * DT, data.qpos[qadr], data.qvel[dofs])
                mujoco.mj_step(model, data)

        def reduced_run(integrator):
            return lambda: closedloop.simulate_reduced(coords, theta0, np.zeros(n), law, dt=DT, duration=duration, integrator=integrator)

        times = interleaved({"mj": mj_loop, **{integrator: reduced_run(integrator) for integrator in FIXED_STEP}}, repeats)
        mj = times["mj"] / steps
        rows.append((f"{name}: mj_step loop + Python law, per step", mj, mj, "mj loop"))
        for integrator in FIXED_STEP:
            label = FIXED_STEP[integrator]
            rows.append((f"{name}: generic reduced, {label}, per step (max error {errors[integrator]:.2g} rad)", times[integrator] / steps, mj, "mj loop"))
        accurate = [i for i in FIXED_STEP if errors[i] <= ACCURACY_BOUND]
        if accurate:
            best = min(accurate, key=lambda i: times[i])
            rows.append((f"{name}: cheapest within {ACCURACY_BOUND:g} rad: {FIXED_STEP[best]} ({errors[best]:.2g} rad)", times[best] / steps, mj, "mj loop"))
        else:
            print(f"{name}: no fixed-step integrator within {ACCURACY_BOUND:g} rad at dt = {DT:g} s")
        # Batched: B runs from scattered starts, the same gains; mujoco.rollout with the PD as actuators.
        rng = np.random.default_rng(0)
        X0 = theta0 + 0.01 * rng.normal(size=(batch, n))
        kp, kd = float(law.kp[0]), float(law.kd[0])
        batch_law = closedloop.FeedForwardPD(mech, law.t0, law.step, *(t[..., 0] for t in law.tables), np.full(batch, kp), np.full(batch, kd))
        actuated = _twin_with_actuators(spec, kp, kd)
        adata = mujoco.MjData(actuated)
        full = mujoco.mjtState.mjSTATE_FULLPHYSICS
        state = np.zeros((batch, mujoco.mj_stateSize(actuated, full)))
        cdata = coords.create_data()
        for b in range(batch):
            mujoco.mj_resetData(actuated, adata)
            twin.data = adata  # write the state through the twin's joint maps
            twin._set_state(coords.configuration(X0[b], cdata), np.zeros(mech.model.nv))
            mujoco.mj_getState(actuated, adata, state[b], full)
        twin.data = data
        combined = batch_law.combined[::2][:batch_steps, :, 0]  # the 1 ms grid points: tau_ff + kp theta_d + kd theta_dot_d
        control = np.ascontiguousarray(np.broadcast_to(combined, (batch, batch_steps, n)))
        mj_datas = [mujoco.MjData(actuated)]
        mujoco.rollout.rollout(actuated, mj_datas, state, control)  # warm-up
        times = interleaved({
            "theirs": lambda: mujoco.rollout.rollout(actuated, mj_datas, state, control),
            "ours": lambda: closedloop.rollout(coords, X0, np.zeros((batch, n)), batch_law, dt=DT, duration=batch_steps * DT,
                                               integrator="semi_implicit_euler"),
        }, max(1, repeats - 1))
        theirs, ours = times["theirs"] / (batch * batch_steps), times["ours"] / (batch * batch_steps)
        rows += [
            (f"{name}: mujoco.rollout, 1 thread, B = {batch}, per run-step", theirs, theirs, "mujoco.rollout"),
            (f"{name}: generic rollout, semi-implicit Euler, B = {batch}, per run-step", ours, theirs, "mujoco.rollout"),
        ]
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=3, help="rounds per timing (default 3)")
    parser.add_argument("--batch", type=int, nargs="+", default=[256, 1024], help="batch sizes B (default 256 1024)")
    parser.add_argument("--batch-steps", type=int, default=500, help="steps of each batched rollout (default 500)")
    parser.add_argument("--generic-steps", type=int, default=1000, help="steps of each generic single run (default 1000)")
    parser.add_argument("--generic-batch", type=int, default=256, help="B of the generic rollouts (default 256)")
    parser.add_argument("--generic-batch-steps", type=int, default=20, help="steps of each generic rollout (default 20)")
    parser.add_argument("--only-generic", action="store_true", help="time only the five test mechanisms")
    args = parser.parse_args(argv)
    logging.getLogger("rrc_rrs_pin").setLevel(logging.ERROR)
    mech = rrc_rrs_mechanism()
    start = time.perf_counter()
    rows = []
    if not args.only_generic:
        rows += single_trajectory(mech, args.repeats)
        for batch in args.batch:
            rows += batched(mech, batch, args.repeats, args.batch_steps)
        rows += inverse_dynamics(mech, args.repeats)
    rows += generic_mechanisms(args.repeats, args.generic_steps, args.generic_batch, args.generic_batch_steps)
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
