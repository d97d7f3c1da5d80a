"""Cost of the partial closures: one exact KKT solve and one closure kinematics pass, per cut of the same mechanism.

Rows: the four-bar of tests/models/partial.py cut at a point (lcaba can take
it), at a hinge (exact KKT only) and at a weld; the delta with ball-jointed
rods against the delta with distance rods. Times are best-of, as ratios to
one bare ``pin.lcaba`` on the point cut measured in the same run.

Run alone: ``PYTHONPATH=. python scripts/bench_partial_closures.py``.
"""

from __future__ import annotations

import tempfile
import timeit
from pathlib import Path

import numpy as np
import pinocchio as pin

from rrc_rrs_pin import closedloop
from tests.models import mechanisms, partial


def best_of(function, repeats: int = 5, number: int = 200) -> float:
    """Best time of one call of ``function`` [s]."""
    return min(timeit.repeat(function, repeat=repeats, number=number)) / number


def rows(mech, theta, guess=None):
    q = closedloop.assemble(mech, theta, guess).q
    data = mech.create_data()
    v = closedloop.consistent_velocity(mech, data, q, np.ones(len(theta)))
    tau = np.zeros(len(theta))
    solver = closedloop.DynamicsSolver(mech, calibrate_at=(q, v, tau))
    kinematics = best_of(lambda: (closedloop.closure_jacobian(mech, data, q), closedloop.closure_drift(mech, data, q, v)))
    kkt = best_of(lambda: solver.kkt(q, v, tau))
    lcaba = None if mech.partial_closures else best_of(lambda: solver.lcaba(q, v, tau))
    return kinematics, kkt, lcaba


def main() -> None:
    folder = Path(tempfile.mkdtemp())
    cases = {f"four-bar, {way}": (closedloop.load_mechanism(*paths, visuals=False), [0.4]) for way, paths in partial.four_bar_three_ways(folder).items()}
    cases["delta, ball-jointed rods"] = (closedloop.load_mechanism(*mechanisms.delta().write(folder / "ball"), visuals=False), [0.1, -0.05, 0.2])
    cases["delta, distance rods"] = (closedloop.load_mechanism(*partial.distance_delta(folder / "distance"), visuals=False), [0.1, -0.05, 0.2])
    point = cases["four-bar, point"][0]
    guess = pin.neutral(point.model)
    guess[point.joint_index_q("coupler_joint")] = 0.5
    q = closedloop.assemble(point, [0.4], guess).q
    data = point.create_data()
    pin.computeJointMinimalOrdering(point.model, data, point.constraint_models)
    settings = pin.ProximalSettings(1e-12, 1e-6, 40)
    cdatas = point.create_constraint_datas()
    bare = best_of(lambda: pin.lcaba(point.model, data, q, np.zeros(3), np.zeros(3), point.constraint_models, cdatas, settings))
    print(f"one bare pin.lcaba on the point-cut four-bar: {bare * 1e6:.1f} us")
    print(f"{'mechanism':28s} {'J + Jdot v':>12s} {'exact KKT':>12s} {'lcaba (checked)':>16s}")
    for name, (mech, theta) in cases.items():
        g = None
        if name.startswith("four-bar"):
            g = pin.neutral(mech.model)
            g[mech.joint_index_q("coupler_joint")] = 0.5
        kinematics, kkt, lcaba = rows(mech, theta, g)
        fast = "cannot" if lcaba is None else f"{lcaba / bare:.1f}x"
        print(f"{name:28s} {kinematics / bare:11.1f}x {kkt / bare:11.1f}x {fast:>16s}")


if __name__ == "__main__":
    main()
