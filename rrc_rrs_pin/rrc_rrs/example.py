"""The paper's example end to end: trajectory -> kinematics -> torques -> inertia -> summary.

The run streams: it takes the motion :data:`CHUNK` samples at a time, checks
each chunk for singularities (:class:`~rrc_rrs_pin.rrc_rrs.singularity.MotionTracker`),
solves the inverse kinematics once per chunk (:func:`kinematics.tree_motion`)
and feeds that one motion to both the driving torques and J-hat, appends the
chunk to the CSV, and keeps only running statistics and at most
:data:`KEPT_SAMPLES` samples for the figures and the animation. Memory
therefore does not grow with the number of samples.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from . import analysis, dynamics, kinematics
from .. import closedloop
from .config import RunConfig
from .model import Mechanism
from ..outputs import CsvStream
from .singularity import MotionTracker
from .trajectory import sample_times

CHUNK = 2000
"""Samples per batch: the progress bar's step, and the bound on the run's working memory."""

KEPT_SAMPLES = 4001
"""Most samples kept for the figures and the animation; a longer run keeps every k-th and the last."""

CSV_COLUMNS = (
    "t", "x_p", "z_p", "gamma", "theta1", "theta2", "theta3", "omega1", "omega2", "omega3",
    "tau1", "tau2", "tau3", "J11", "J22", "J33", "J12", "J13", "J23",
)  # fmt: skip
"""Columns of trajectory.csv, in SI units [s, m, m, rad, rad, rad/s, N m, kg m^2]."""

CSV_BYTES_PER_SAMPLE = len(CSV_COLUMNS) * 25
"""Upper bound of one CSV row [bytes]: a float's repr takes at most 24 characters, plus its comma."""


@dataclasses.dataclass(frozen=True)
class ExampleResult:
    """The computed example: its summary and the samples kept for figures and animation.

    The kept samples are every ``stride``-th sample and the last one; all of
    them when the run has at most :data:`KEPT_SAMPLES` (the paper's 2001 do).

    Attributes:
        config: what was run.
        summary: the summary.json contents, over every sample.
        closure_rank: rank of the closure Jacobian at the first sample.
        stride: the spacing of the kept samples, in samples.
        t: kept times (n,) [s].
        pose: kept platform poses (n, 3) [m, m, rad].
        theta, omega, tau: kept actuator angles [rad], rates [rad/s], torques [N m], (n, 3).
        inertia: kept signed entries J11, J22, J33, J12, J13, J23 of J-hat, (n, 6) [kg m^2].
        q: kept tree configurations, closures satisfied, (n, nq).
    """

    config: RunConfig
    summary: dict
    closure_rank: int
    stride: int
    t: np.ndarray
    pose: np.ndarray
    theta: np.ndarray
    omega: np.ndarray
    tau: np.ndarray
    inertia: np.ndarray
    q: np.ndarray


def run_example(
    mech: Mechanism,
    config: RunConfig,
    progress: Callable[[int], None] | None = None,
    *,
    csv: CsvStream | None = None,
) -> ExampleResult:
    """Compute the example's kinematics, torques, inertia and statistics, chunk by chunk.

    Args:
        mech: the mechanism built from ``config.params``.
        config: trajectory, working mode and sampling.
        progress: called with the number of samples done after each chunk.
        csv: a stream with :data:`CSV_COLUMNS` that receives every sample, or None.

    Raises:
        UnreachablePoseError: a sample is out of reach; the message gives its time.
        SingularMotionError: the motion meets or crosses a singularity; the
            message gives its kind, the time interval and the leg or Jx.
    """
    n = config.samples
    stride = max(1, -(-(n - 1) // (KEPT_SAMPLES - 1)))
    tracker = MotionTracker(config.params, config.mode)
    statistics = analysis.MotionStatistics()
    kept: list[np.ndarray] = []
    rank = None
    for start in range(0, n, CHUNK):
        t = sample_times(config.trajectory.duration, n, start, min(n, start + CHUNK))
        samples = config.trajectory.sample(t)
        tracker.update(t, samples.pose)
        motion = kinematics.tree_motion(mech, samples.pose, samples.pose_dot, samples.pose_ddot, config.mode)
        # One motion feeds both: the inverse kinematics runs once per sample.
        tau = dynamics.driving_torques(mech, motion).tau
        inertia = dynamics.inertia_entries(dynamics.generalized_inertia(mech, motion))
        legs = motion.legs
        statistics.update(t, legs.theta, legs.theta_dot, tau, inertia)
        table = np.column_stack([t, samples.pose, legs.theta, legs.theta_dot, tau, inertia])
        if csv is not None:
            csv.write(table)
        index = np.arange(start, start + len(t))
        keep = (index % stride == 0) | (index == n - 1)
        kept.append(np.column_stack([table[keep], motion.q[keep]]))
        if rank is None:
            rank = closedloop.mobility_report(mech, motion.q[0]).rank
        if progress is not None:
            progress(len(t))
    summary = analysis.summary_of(statistics.report(), parameters=config.params, working_mode=config.mode.name)
    summary["conditioning"] = tracker.conditioning_minimum.to_dict()
    rows = np.concatenate(kept)
    columns = np.split(rows, np.cumsum([1, 3, 3, 3, 3, 6]), axis=1)
    t, pose, theta, omega, tau, inertia, q = columns
    return ExampleResult(config, summary, rank, stride, t[:, 0], pose, theta, omega, tau, inertia, q)
