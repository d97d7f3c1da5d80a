"""Benchmark: the 2-RRC/1-RRS closed-form kinematics, as ratios to bare Pinocchio calls of the same run.

Rows: forward kinematics (every assembly, and the one of a mode) against one
``pin.rnea`` and against the generic damped-Newton ``closedloop.assemble``
from a nearby guess; the trajectory's motion (q, v, a, G) per sample against
one ``pin.rnea``. Each timing is the best of several repeats.
"""

import argparse
import logging
import timeit

import numpy as np
import pinocchio as pin

from rrc_rrs_pin import closedloop
from rrc_rrs_pin.rrc_rrs import kinematics
from rrc_rrs_pin.rrc_rrs.model import rrc_rrs_mechanism
from rrc_rrs_pin.rrc_rrs.trajectory import CycloidTrajectory, sample_times
from rrc_rrs_pin.rrc_rrs.working_modes import PAPER_MODE


def best_of(function, repeats: int, number: int = 1) -> float:
    """Best time of one call of ``function`` [s] over ``repeats`` rounds of ``number`` calls."""
    return min(timeit.repeat(function, repeat=repeats, number=number)) / number


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="rounds per timing (default 5)")
    args = parser.parse_args(argv)
    logging.getLogger("rrc_rrs_pin").setLevel(logging.ERROR)

    mech = rrc_rrs_mechanism(visuals=False)
    trajectory = CycloidTrajectory()
    samples = trajectory.sample(sample_times(trajectory.duration, 20001))  # 20 s at 1 kHz
    n = len(samples.t)

    pose = np.array([0.02, 0.25, 0.1])
    ik = kinematics.inverse_kinematics(mech, pose, PAPER_MODE)
    data = mech.create_data()
    zero = np.zeros(mech.model.nv)
    rnea = best_of(lambda: pin.rnea(mech.model, data, ik.q, zero, zero), args.repeats, 2000)

    every = best_of(lambda: kinematics.assembly_modes(mech.params, ik.theta), args.repeats, 20)
    fk = best_of(lambda: kinematics.forward_kinematics(mech, ik.theta, PAPER_MODE), args.repeats, 20)
    guess = kinematics.inverse_kinematics(mech, pose + [0.01, -0.01, 0.05], PAPER_MODE).q
    generic = best_of(lambda: closedloop.assemble(mech, ik.theta, guess), args.repeats, 5)
    motion = best_of(lambda: kinematics.motion(mech, samples, PAPER_MODE), args.repeats) / n
    inverse = best_of(lambda: kinematics.inverse_kinematics(mech, samples.pose, PAPER_MODE), args.repeats) / n

    us = 1e6
    print(f"2-RRC/1-RRS kinematics, nv = {mech.model.nv}; best of {args.repeats} rounds; one bare rnea {rnea * us:.2f} us")
    rows = {
        "every assembly of one theta (assembly_modes)": (every, rnea, "rnea"),
        "forward kinematics in one mode, per call": (fk, rnea, "rnea"),
        "  ... against the generic closedloop.assemble from a near guess": (fk, generic, "assemble"),
        f"trajectory motion q, v, a, G, per sample ({n} samples)": (motion, rnea, "rnea"),
        "inverse kinematics q, per sample": (inverse, rnea, "rnea"),
    }
    width = max(map(len, rows))
    print("\n".join(f"{label:<{width}}  {t * us:9.2f} us  = {t / ref:7.2f} x one {what}" for label, (t, ref, what) in rows.items()))

if __name__ == "__main__":
    main()
