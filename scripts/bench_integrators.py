"""Benchmark: cost per simulated second of the error-controlled integrator, fixed RK4 and MuJoCo's mj_step.

Rows, for the paper's 2-RRC/1-RRS under computed torque along its
trajectory and for the 1 s passive swing from rest of each test mechanism
(tests/models), at an output step of 1 ms:
- ``simulate(method="dopri5")``, the default: Dormand-Prince 5(4), exact KKT accelerations;
- ``simulate(method="rk4")``: fixed 1 ms steps, lcaba;
- a Python loop of ``mujoco.mj_step`` at 1 ms on the mechanism's MuJoCo twin,
  its closures as MuJoCo equality constraints (soft: context for the cost only,
  not an accuracy reference).
Each row gives the wall time and the forward-dynamics evaluations per
simulated second, and an accuracy figure: the energy error over the peak
kinetic energy (passive swings) or the tracking error (the paper). Each
figure is the best of ``--repeats`` runs in this one process.

    PYTHONPATH=. python scripts/bench_integrators.py [--repeats 2] [--paper-duration 4]
"""

from __future__ import annotations

import argparse
import logging
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from rrc_rrs_pin import closedloop
from rrc_rrs_pin.rrc_rrs import dynamics, kinematics
from tests.oracles import mjcf
from rrc_rrs_pin.rrc_rrs.model import rrc_rrs_mechanism
from rrc_rrs_pin.rrc_rrs.trajectory import CycloidTrajectory
from tests.models.heavy_five_bar import ELBOW_GUESS, THETA0, heavy_five_bar
from tests.models.mujoco_reference import MujocoReference
from tests.test_closedloop_mechanisms import CASES

DT = 1e-3  # [s]


def best_time(function, repeats: int):
    """(best wall time [s], the last result) over ``repeats`` calls."""
    best, result = np.inf, None
    for _ in range(repeats):
        start = time.perf_counter()
        result = function()
        best = min(best, time.perf_counter() - start)
    return best, result


def mujoco_twin(spec, pin_model) -> MujocoReference:
    """The test mechanism's MJCF with its closures as equality constraints, and its state mapping.

    The equality constraints leave the joints' addresses as they are, so the
    open tree's mapping (MujocoReference) serves the closed model too.
    """
    equality = "".join(f'<{"connect" if kind == "3d" else "weld"} site1="{s1}" site2="{s2}"/>' for _, kind, s1, s2 in spec.closures)
    xml = spec.mjcf().replace("</mujoco>", f'  <option timestep="{DT}"/>\n  <equality>{equality}</equality>\n</mujoco>')
    twin = MujocoReference(spec, pin_model)
    twin.model = mujoco.MjModel.from_xml_string(xml)
    twin.data = mujoco.MjData(twin.model)
    return twin


def mj_loop(twin: MujocoReference, q0, v0, duration: float, law) -> float:
    """mj_step from (q0, v0) over ``duration``, the law's torques as generalized forces on the actuated joints."""
    twin._set_state(q0, v0)
    model, data = twin.model, twin.data
    for k in range(int(round(duration / DT))):
        data.qfrc_applied[twin.actuated_dofs] = law(k * DT, data.qpos, data.qvel)
        mujoco.mj_step(model, data)
    return float(np.linalg.norm(data.qpos))


def energy_error(mech, sim) -> float:
    energy = closedloop.mechanical_energy(mech, sim.q, sim.v)
    kinetic = energy - closedloop.mechanical_energy(mech, sim.q, np.zeros_like(sim.v))
    return float(np.abs(energy - energy[0]).max() / kinetic.max())


def passive_rows(name, spec, mech, q0, repeats):
    na, nv = len(mech.actuated), mech.model.nv

    def law(t, q, v):
        return np.zeros(na)

    rows = []
    for method in ("dopri5", "rk4"):
        try:
            wall, sim = best_time(lambda: closedloop.simulate(mech, q0, np.zeros(nv), law, dt=DT, duration=1.0, method=method), repeats)
            note = f"energy error {energy_error(mech, sim):.1e}, drift {sim.closure_drift:.0e}"
            rows.append((name, method, wall, sim.evaluations, f"{sim.steps} steps, {sim.rejected} rejected; {note}"))
        except closedloop.SimulationError as error:
            rows.append((name, method, np.nan, np.nan, f"FAILED at t = {error.time:.3g} s: {str(error.cause)[:60]}"))
    twin = mujoco_twin(spec, mech.model)
    wall, _ = best_time(lambda: mj_loop(twin, q0, np.zeros(nv), 1.0, law), repeats)
    rows.append((name, "mj_step loop", wall, 1000, "soft equality constraints"))
    return rows


def paper_rows(duration, repeats):
    logging.getLogger("rrc_rrs_pin.rrc_rrs.model").setLevel(logging.ERROR)
    mech = rrc_rrs_mechanism()
    trajectory = CycloidTrajectory()
    law = dynamics.computed_torque(mech, trajectory, DT, duration=duration)
    q0, v0 = kinematics.trajectory_state(mech, trajectory, 0.0)
    rows = []
    for method in ("dopri5", "rk4"):
        wall, sim = best_time(lambda: closedloop.simulate(mech, q0, v0, law, dt=DT, duration=duration, method=method), repeats)
        theta_ref = kinematics.solve_legs(mech.params, trajectory.sample(sim.t).pose)[0]
        error = np.abs(dynamics.actuator_angles(mech, sim.q) - theta_ref).max()
        rows.append(("2-RRC/1-RRS", method, wall / duration, sim.evaluations / duration, f"{sim.steps} steps; tracking error {error:.1e} rad"))
    model = mjcf.load_model(mech.params, timestep=DT)
    data = mujoco.MjData(model)
    names = [mech.model.names[j] for j in range(1, mech.model.njoints)]
    qadr = np.array([model.joint(n).qposadr[0] for n in names])
    vadr = np.array([model.joint(n).dofadr[0] for n in names])

    def loop():
        mujoco.mj_resetData(model, data)
        data.qpos[qadr] = q0[[mech.joint_index_q(n) for n in names]]
        data.qvel[vadr] = v0[[mech.joint_index_v(n) for n in names]]
        for k in range(int(round(duration / DT))):
            data.ctrl[:] = law(k * DT, data.qpos, data.qvel)  # the MJCF keeps the tree's joint order
            mujoco.mj_step(model, data)

    wall, _ = best_time(loop, repeats)
    rows.append(("2-RRC/1-RRS", "mj_step loop", wall / duration, 1000, "soft equality constraints"))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--paper-duration", type=float, default=4.0, help="simulated seconds of the paper's trajectory")
    args = parser.parse_args()
    logging.getLogger("rrc_rrs_pin.closedloop._simulate").setLevel(logging.ERROR)  # the singularity passes are in the notes' counts
    cases = {name: (builder(), yaml, theta, guess) for name, (builder, yaml, theta, guess) in CASES.items()}
    cases["heavy_five_bar"] = (heavy_five_bar(), False, list(THETA0), ELBOW_GUESS)
    rows = paper_rows(args.paper_duration, args.repeats)
    with tempfile.TemporaryDirectory() as folder:
        for name, (spec, yaml, theta, guess) in cases.items():
            urdf, closures = spec.write(Path(folder) / name, yaml=yaml)
            mech = closedloop.load_mechanism(urdf, closures, visuals=False)
            q_guess = pin.neutral(mech.model)
            for joint, value in guess.items():
                q_guess[mech.joint_index_q(joint)] = value
            rows += passive_rows(name, spec, mech, closedloop.assemble(mech, theta, q_guess).q, args.repeats)
    print(f"{'mechanism':<16} {'route':<13} {'wall s / sim s':>14} {'evals / sim s':>13}  notes")
    for name, route, wall, evaluations, note in rows:
        print(f"{name:<16} {route:<13} {wall:>14.3f} {evaluations:>13.0f}  {note}")


if __name__ == "__main__":
    main()
