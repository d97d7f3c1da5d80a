"""The paper's 2-RRC/1-RRS: driving torques along its example trajectory, fast route and generic route.

Run from the repository root:  PYTHONPATH=. python examples/paper_inverse_dynamics.py
"""

import logging

import numpy as np

from rrc_rrs_pin import closedloop
from rrc_rrs_pin.rrc_rrs import dynamics
from rrc_rrs_pin.rrc_rrs.model import rrc_rrs_mechanism
from rrc_rrs_pin.rrc_rrs.trajectory import CycloidTrajectory, sample_times


def main() -> None:
    logging.basicConfig(level=logging.ERROR)  # the paper's platform inertia is unphysical; the model says so
    mech = rrc_rrs_mechanism()
    trajectory = CycloidTrajectory()
    samples = trajectory.sample(sample_times(trajectory.duration, 2001))

    # The fast route: closed-form motion, one batched rnea.
    fast = dynamics.driving_torques(mech, samples)
    print("max |tau_i| over the 20 s [N m]:", np.abs(fast.tau).max(axis=0).round(4))

    # The generic route (closure Jacobian, no closed form) on a few of the same states.
    k = [0, 500, 1000, 1500, 2000]
    generic = closedloop.inverse_dynamics(mech, fast.motion.q[k], fast.motion.v[k], fast.motion.a[k])
    gap = np.abs(generic.tau - fast.tau[k]).max() / np.abs(fast.tau[k]).max()
    print(f"generic route vs closed form at {len(k)} samples: relative difference {gap:.1e}")
    print(closedloop.mobility_report(mech, fast.motion.q[0]))


if __name__ == "__main__":
    main()
