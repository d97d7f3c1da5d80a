"""A PD-gain study for any mechanism: a (Kd, Kp) grid of feed-forward-plus-PD runs, simulated at once and scored.

Every pair drives the same reference with the same feed-forward
(``FeedForwardPD``); the B = nkd x nkp runs go through one batched
``rollout``. Each run is scored by the RMS and the largest actuator tracking
error theta - theta_d [rad or m] and its peak torque; the best pair has the
smallest RMS error among the runs that completed and kept their peak torque
within the limit. The plant may differ from the controller's model (other
coordinates), which is what makes the gains matter: without a mismatch, or
an error at the start, the feed-forward alone tracks exactly.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ._errors import ParameterError
from ._laws import FeedForwardPD
from ._rollout import rollout

DEFAULT_TORQUE_HEADROOM = 1.5
"""Default torque limit of the best pair: this many times the feed-forward's peak torque [-]."""


@dataclasses.dataclass(frozen=True)
class GainSweep:
    """The result of a gain study on a (Kd, Kp) grid.

    Attributes:
        kp: Kp values, shape (nkp,).
        kd: Kd values, shape (nkd,).
        rms_error: RMS over time and actuators of theta - theta_d, shape (nkd, nkp); NaN if failed.
        max_error: largest |theta_i - theta_d,i|, shape (nkd, nkp); NaN if failed.
        peak_torque: largest |tau_i|, shape (nkd, nkp); NaN if failed.
        completed: whether each run reached the end, shape (nkd, nkp).
        best: (kp, kd) of the best pair, or None when no run qualifies.
        workload: what was simulated, for a summary.
    """

    kp: np.ndarray
    kd: np.ndarray
    rms_error: np.ndarray
    max_error: np.ndarray
    peak_torque: np.ndarray
    completed: np.ndarray
    best: tuple[float, float] | None
    workload: dict


def check_gains(kp, kd, torque_limit: float | None) -> tuple[np.ndarray, np.ndarray]:
    """kp, kd as 1-D float arrays; ParameterError on empty or non-finite grids or a torque limit <= 0."""
    kp, kd = np.asarray(kp, dtype=float), np.asarray(kd, dtype=float)
    if kp.ndim != 1 or kd.ndim != 1 or not kp.size or not kd.size or np.any(~np.isfinite(kp)) or np.any(~np.isfinite(kd)):
        raise ParameterError(f"kp and kd must be non-empty 1-D arrays of finite gains, got shapes {kp.shape}, {kd.shape}")
    if torque_limit is not None and not (torque_limit > 0 and math.isfinite(torque_limit)):
        raise ParameterError(f"torque_limit must be a finite number > 0, got {torque_limit!r}")
    return kp, kd


def score_gains(kp, kd, theta, theta_d, tau, completed, torque_limit: float, workload: dict) -> GainSweep:
    """Score B = nkd x nkp runs (module docstring) into a :class:`GainSweep`.

    Args:
        kp, kd: the grid's values, (nkp,) and (nkd,); run b is pair (kp[b % nkp], kd[b // nkp]).
        theta: the runs' actuator positions, (B, N, na).
        theta_d: the reference's, (N, na).
        tau: the runs' torques, (B, N, na).
        completed: which runs reached the end, (B,).
        torque_limit: the peak torque a best pair may use.
        workload: what was simulated.
    """
    error = theta - theta_d[None]
    rms = np.sqrt(np.mean(error**2, axis=(1, 2)))
    max_error = np.max(np.abs(error), axis=(1, 2))
    peak = np.max(np.abs(tau), axis=(1, 2))
    rms[~completed] = max_error[~completed] = peak[~completed] = np.nan
    eligible = completed & (peak <= torque_limit)
    KP, KD = np.meshgrid(kp, kd)  # (nkd, nkp)
    best = None
    if eligible.any():
        k = int(np.nanargmin(np.where(eligible, rms, np.nan)))
        best = (float(KP.ravel()[k]), float(KD.ravel()[k]))
    shape = KP.shape
    return GainSweep(kp, kd, rms.reshape(shape), max_error.reshape(shape), peak.reshape(shape), completed.reshape(shape), best, workload)


def gain_sweep(
    model_coordinates,
    reference,
    kp,
    kd,
    *,
    x0,
    x_dot0,
    dt: float,
    plant_coordinates=None,
    torque_limit: float | None = None,
    integrator: str = "semi_implicit_euler",
) -> GainSweep:
    """Simulate every (Kp, Kd) pair of the grid kp x kd at once on the plant and score it (module docstring).

    Args:
        model_coordinates: the controller's model, whose reduced inverse
            dynamics is the feed-forward (``FeedForwardPD.tracking``).
        reference: (t, x, x_dot, x_ddot) of the reference motion on a uniform
            grid of step dt / 2 (RK4's stages fall on it), shapes (N,), (N, n).
        kp, kd: the gain values, each 1-D.
        x0, x_dot0: every run's start, (n,) each.
        dt: the step [s].
        plant_coordinates: the simulated plant (default: the model).
        torque_limit: the peak torque a pair may use to be chosen best
            (None: :data:`DEFAULT_TORQUE_HEADROOM` times the feed-forward's peak).
        integrator: the rollout's integrator.

    Raises:
        ParameterError: on bad gains, limit, reference or start.
    """
    kp, kd = check_gains(kp, kd, torque_limit)
    t, x, x_dot, x_ddot = reference
    KP, KD = np.meshgrid(kp, kd)
    law = FeedForwardPD.tracking(model_coordinates, t, x, x_dot, x_ddot, KP.ravel(), KD.ravel())
    plant = model_coordinates if plant_coordinates is None else plant_coordinates
    B = KP.size
    duration = float(t[-1] - t[0])
    run = rollout(plant, np.tile(x0, (B, 1)), np.tile(x_dot0, (B, 1)), law, dt=dt, duration=duration, integrator=integrator)
    # theta_d at the run's times: the reference's grid points (its step is dt / 2).
    stride = int(round(dt / law.step))
    theta_d = law.tables[1][::stride, :, 0][: len(run.t)]
    if torque_limit is None:
        torque_limit = DEFAULT_TORQUE_HEADROOM * float(np.max(np.abs(law.tables[0])))
    workload = {"duration_s": duration, "dt_s": dt, "integrator": integrator, "pairs": B, "torque_limit": float(torque_limit)}
    return score_gains(kp, kd, run.theta, theta_d, run.tau, run.completed, torque_limit, workload)


__all__ = ["DEFAULT_TORQUE_HEADROOM", "GainSweep", "check_gains", "gain_sweep", "score_gains"]
