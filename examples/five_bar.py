"""A planar five-bar from its files: load, assemble, inverse (batched) and forward dynamics, a short passive fall.

Run from the repository root:  PYTHONPATH=. python examples/five_bar.py
"""

from pathlib import Path

import numpy as np
import pinocchio as pin

from rrc_rrs_pin import closedloop

HERE = Path(__file__).resolve().parent / "five_bar"


def main() -> None:
    mech = closedloop.load_mechanism(HERE / "five_bar.urdf", HERE / "five_bar.closures.toml")
    same = closedloop.load_mechanism(HERE / "five_bar.urdf", HERE / "robot.yaml", visuals=False)
    assert same.actuated == mech.actuated  # both closures formats say the same thing

    # Assemble with the motors at 110 and 70 degrees, elbows bent outward (the guess picks the branch).
    guess = pin.neutral(mech.model)
    guess[mech.joint_index_q("left_elbow")], guess[mech.joint_index_q("right_elbow")] = -1.3, 1.3
    assembly = closedloop.assemble(mech, np.radians([110.0, 70.0]), guess)
    print(f"assembled in {assembly.iterations} Newton steps, closure residual {assembly.residual:.1e} m")
    print(closedloop.mobility_report(mech, assembly.q))

    # Torques along a 1 s circle-like motion of the motors.
    t = np.linspace(0.0, 1.0, 101)
    w = 2 * np.pi
    theta = np.radians([110.0, 70.0]) + 0.2 * np.column_stack([np.sin(w * t), np.cos(w * t) - 1])
    theta_dot = 0.2 * w * np.column_stack([np.cos(w * t), -np.sin(w * t)])
    theta_ddot = -0.2 * w**2 * np.column_stack([np.sin(w * t), np.cos(w * t)])
    motion = closedloop.trajectory_inverse_dynamics(mech, theta, theta_dot, theta_ddot, assembly.q)
    print(f"max |tau| along the motion: {np.abs(motion.tau).max(axis=0).round(3)} N m")

    # The motion it solved (q, v, a, G), reused: the inertia the motors see, all samples in one batched pass.
    J_hat = closedloop.generalized_inertia(mech, motion.motion, workspace=closedloop.DynamicsWorkspace(mech))
    print(f"J-hat at t = 0: {J_hat[0].round(3).tolist()} kg m^2, smallest eigenvalue along the motion {np.linalg.eigvalsh(J_hat).min():.3f}")

    # Forward dynamics of those torques gives the motion back.
    k = 40
    forward = closedloop.forward_dynamics(mech, motion.q[k], motion.v[k], motion.tau[k])
    print(f"FD(ID) at t = {t[k]:.2f} s: theta_ddot error {np.abs(forward.theta_ddot - theta_ddot[k]).max():.1e} rad/s^2")

    # Let it fall for 0.5 s with the motors off.
    sim = closedloop.simulate(mech, assembly.q, np.zeros(mech.model.nv), lambda t, q, v: np.zeros(2), dt=1e-3, duration=0.5)
    energy = closedloop.mechanical_energy(mech, sim.q, sim.v)
    print(f"passive fall: closure drift {sim.closure_drift:.1e} m, energy change {np.abs(energy - energy[0]).max():.1e} J")


if __name__ == "__main__":
    main()
