"""The paper's example end to end: trajectory -> kinematics -> torques -> inertia -> summary."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from . import analysis, closures, dynamics, kinematics
from .config import RunConfig
from .errors import SingularConfigurationError, UnreachablePoseError
from .model import Mechanism
from .trajectory import PoseSamples, sample_times

CHUNK = 500
"""Samples per inverse-dynamics batch: the progress bar's step."""

CSV_COLUMNS = (
    "t", "x_p", "z_p", "gamma", "theta1", "theta2", "theta3", "omega1", "omega2", "omega3",
    "tau1", "tau2", "tau3", "J11", "J22", "J33", "J12", "J13", "J23",
)  # fmt: skip
"""Columns of trajectory.csv, in SI units [s, m, m, rad, rad, rad/s, N m, kg m^2]."""


@dataclasses.dataclass(frozen=True)
class ExampleResult:
    """The computed example.

    Attributes:
        config: what was run.
        samples: the platform's motion at N instants.
        theta, omega, tau: actuator angles [rad], rates [rad/s], torques [N m], (N, 3).
        inertia: the signed entries J11, J22, J33, J12, J13, J23 of J-hat, (N, 6) [kg m^2].
        q: the tree configurations, closures satisfied, (N, nq).
        closure_rank: rank of the closure Jacobian at the first sample.
        summary: the summary.json contents.
    """

    config: RunConfig
    samples: PoseSamples
    theta: np.ndarray
    omega: np.ndarray
    tau: np.ndarray
    inertia: np.ndarray
    q: np.ndarray
    closure_rank: int
    summary: dict

    def columns(self) -> dict[str, np.ndarray]:
        """The trajectory.csv columns by name."""
        values = np.column_stack([self.samples.t, self.samples.pose, self.theta, self.omega, self.tau, self.inertia])
        return dict(zip(CSV_COLUMNS, values.T))


def run_example(mech: Mechanism, config: RunConfig, progress: Callable[[int], None] | None = None) -> ExampleResult:
    """Compute the example's kinematics, torques, inertia and statistics.

    Args:
        mech: the mechanism built from ``config.params``.
        config: trajectory, working mode and sampling.
        progress: called with the number of samples done after each batch.

    Raises:
        UnreachablePoseError: a sample is out of reach; the message gives its time.
        SingularConfigurationError: a sample is singular; the message gives its time.
    """
    t = sample_times(config.trajectory.duration, config.samples)
    samples = config.trajectory.sample(t)
    try:
        kinematics.inverse_kinematics(mech, samples.pose, config.mode)  # fail fast, before any batch
    except UnreachablePoseError as error:
        k = getattr(error, "index", 0)
        raise UnreachablePoseError(
            f"the trajectory leaves the workspace at t = {t[k]:.4g} s: {error}",
            leg=error.leg, pose=error.pose, excess=error.excess, time=float(t[k]),
        ) from None
    taus, motions = [], []
    for start in range(0, len(t), CHUNK):
        chunk = PoseSamples(*(getattr(samples, f)[start : start + CHUNK] for f in ("t", "pose", "pose_dot", "pose_ddot")))
        try:
            inverse = dynamics.driving_torques(mech, chunk, config.mode)
        except SingularConfigurationError as error:
            raise SingularConfigurationError(f"between t = {chunk.t[0]:.4g} s and {chunk.t[-1]:.4g} s: {error}") from None
        taus.append(inverse.tau)
        motions.append(inverse.motion)
        if progress is not None:
            progress(len(chunk))
    tau = np.concatenate(taus)
    theta = np.concatenate([m.legs.theta for m in motions])
    omega = np.concatenate([m.legs.theta_dot for m in motions])
    q = np.concatenate([m.q for m in motions])
    inertia = dynamics.inertia_entries(dynamics.generalized_inertia(mech, samples.pose, config.mode))
    rank = closures.mobility_report(mech, q[0]).rank
    summary = analysis.summarize(
        t, samples.pose, theta, omega, tau, inertia, parameters=config.params, working_mode=config.mode.name
    )
    return ExampleResult(config, samples, theta, omega, tau, inertia, q, rank, summary)
