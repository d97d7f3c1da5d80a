"""The RSSR cut three ways (tests/models/partial.py): how far apart RK4 leaves the cuts after 1 s, per step.

The cuts have different tree coordinates, so RK4's truncation errors differ;
the gap must shrink at fourth order. Too slow for the test suite (about a
minute at 0.2 ms). Run from the repository root:

    PYTHONPATH=. python scripts/check_partial_cuts.py [dt ...]
"""

import sys
import tempfile
from pathlib import Path

import numpy as np

from rrc_rrs_pin import closedloop
from tests.models import partial
from tests.test_closedloop_partial_closures import RSSR_COMMON, _angle_error, _start


def main(steps: list[float]) -> None:
    files = partial.rssr_three_ways(Path(tempfile.mkdtemp()))
    mechs = {way: closedloop.load_mechanism(*paths, visuals=False) for way, paths in files.items()}
    states = _start(mechs, RSSR_COMMON, [0.3], [-1.5], {})
    for dt in steps:
        sims = {}
        for way, mech in mechs.items():
            solver = closedloop.DynamicsSolver(mech)
            solver.exact = True
            sims[way] = closedloop.simulate(mech, *states[way], lambda t, q, v: np.zeros(1), dt=dt, duration=1.0, solver=solver)
        gaps = _angle_error(mechs, sims, RSSR_COMMON)
        print(f"dt = {dt:.2e} s: largest angle gap from the point cut after 1 s: " + ", ".join(f"{w} {g:.2e} rad" for w, g in sorted(gaps.items())))


if __name__ == "__main__":
    main([float(x) for x in sys.argv[1:]] or [1e-3, 5e-4, 2.5e-4])
