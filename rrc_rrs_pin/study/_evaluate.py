"""One design on its trajectory: reachability, singularity margin, torques, energy, workspace.

The singularity margin of a pose is one signed number [-]:

    reachable:    min(min_i |sin(alpha_i - theta_i)|, |det Jx| / b4)
    unreachable:  min_i reach_margin_i / (l_i1 + l_i2)   (< 0)

The first is zero at an inverse (a leg stretched or folded) or a direct
singularity; the second says how far out of reach the worst leg is, as a
fraction of its length. The two meet at 0 on the reach boundary, where
sin(alpha_i - theta_i) = 0 too, so the margin is continuous, which a
constraint of the optimiser needs.

The torque figures are those of ``python -m rrc_rrs_pin.run`` (summary.json):
the same trajectory sampling, the same inverse dynamics
(:func:`rrc_rrs_pin.rrc_rrs.dynamics.driving_torques`) and the same statistics
(:mod:`rrc_rrs_pin.rrc_rrs.analysis`), so a design's figures re-run through ``run``
agree to rounding.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import traceback
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..rrc_rrs import analysis, dynamics, singularity
from ..rrc_rrs.config import RunConfig
from ..errors import ParameterError, SingularConfigurationError, UnreachablePoseError
from ..rrc_rrs.kinematics import leg_targets
from ..rrc_rrs.model import rrc_rrs_mechanism
from ..rrc_rrs.parameters import Parameters
from ..rrc_rrs.trajectory import PoseSamples, sample_times
from ..rrc_rrs.working_modes import WorkingMode
from ._spec import METRICS, DesignSpace, OptimizeSpec, Study, WorkspaceSpec

STATUSES = ("ok", "unreachable", "singular", "invalid", "error")
"""A design's outcome: evaluated; trajectory out of reach; singular on it; bad parameters; anything else."""


def lean_margin(params: Parameters, poses: np.ndarray, mode: WorkingMode) -> np.ndarray:
    """The signed singularity margin at each pose, shape (N,) [-], by the law of cosines and no SVD.

    The same number as :func:`pose_margin`, by another route and without the
    conditioning index, for the many poses of a workspace volume or a box. In
    leg i's triangle B_i C_i P_i of sides l1, l2 and r = |B_i P_i|:

        cos(alpha - theta) = (r^2 - l1^2 - l2^2) / (2 l1 l2),   so |sin(alpha - theta)| = sqrt(1 - cos^2);
        alpha = phi - s lambda,   cos(lambda) = (l2^2 + r^2 - l1^2) / (2 l2 r),

    lambda being the triangle's angle at P_i and s the mode's kappa sign
    (theta = phi + s kappa), and det Jx / b4 follows from the alphas as in
    :mod:`rrc_rrs_pin.rrc_rrs.singularity`.
    """
    u, w = leg_targets(params, poses)
    l1 = np.array([params.l11, params.l21, params.l31])
    l2 = np.array([params.l12, params.l22, params.l32])
    r = np.hypot(u, w)
    out_of_reach = np.min(np.minimum(l1 + l2 - r, r - np.abs(l1 - l2)) / (l1 + l2), axis=1)
    knee_cos = np.clip((r * r - l1 * l1 - l2 * l2) / (2 * l1 * l2), -1.0, 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        cos_at_p = np.clip((l2 * l2 + r * r - l1 * l1) / (2 * l2 * r), -1.0, 1.0)
    sign = np.array([knee.kappa_sign for knee in mode])
    alpha = np.arctan2(w, u) - sign * np.arccos(np.where(r > 0, cos_at_p, 1.0))
    g = poses[:, 2]
    det = -np.cos(alpha[:, 0]) * (np.sin(alpha[:, 1]) * np.sin(alpha[:, 2] - g) + np.sin(alpha[:, 2]) * np.sin(alpha[:, 1] - g))
    regular = np.minimum(np.min(np.sqrt(1.0 - knee_cos**2), axis=1), np.abs(det))
    return np.where(out_of_reach >= 0, regular, out_of_reach)


@contextlib.contextmanager
def quiet_model_notes():
    """Silence the model's warning about the paper's unrealisable platform inertia while a design is built.

    Only Jx enters the dynamics (see Parameters.platform_inertia_is_physical); a
    sweep would otherwise repeat the note once per design on every worker.
    """
    logger = logging.getLogger("rrc_rrs_pin.rrc_rrs.model")
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        yield
    finally:
        logger.setLevel(level)


def pose_margin(params: Parameters, poses: np.ndarray, mode: WorkingMode) -> tuple[np.ndarray, singularity.SingularityIndicators]:
    """The signed singularity margin at each pose (module docstring), shape (N,) [-], and the indicators."""
    ind = singularity.indicators(params, poses, mode)
    reach = np.array([params.l11 + params.l12, params.l21 + params.l22, params.l31 + params.l32])
    with np.errstate(invalid="ignore"):
        regular = np.minimum(np.min(np.abs(ind.knee_sine), axis=1), np.abs(ind.direct_det))
    margin = np.where(ind.reachable, regular, np.min(ind.reach_margin / reach, axis=1))
    return margin, ind


def unreachable_message(params: Parameters, ind: singularity.SingularityIndicators, poses: np.ndarray, t: np.ndarray) -> str:
    """One line naming the first sample out of reach, its leg, and whether the leg is stretched or folded."""
    k = int(np.argmin(ind.reachable))
    leg = int(np.argmin(ind.reach_margin[k]))
    where = "beyond its outer reach (stretched)" if ind.stretched[k, leg] else "inside its inner reach (folded)"
    x, z, g = poses[k]
    return (
        f"leg {leg + 1} cannot reach (x_p, z_p, gamma) = ({x:.4g}, {z:.4g}, {g:.4g}) at t = {t[k]:.4g} s: "
        f"its target lies {-ind.reach_margin[k, leg]:.3g} m {where}"
    )


def evaluate_recorded(evaluate, values: dict[str, float], unreachable: tuple[type[Exception], ...]) -> DesignResult:
    """``evaluate(values)``, with a bad design's error recorded as its status instead of raised.

    ``unreachable`` are the errors that mean "out of reach"; then a singular
    motion, refused parameters, and anything else (the task boundary: one
    design's failure never stops a study).
    """
    try:
        return evaluate(values)
    except unreachable as error:
        return DesignResult(values, "unreachable", {}, str(error))
    except SingularConfigurationError as error:
        return DesignResult(values, "singular", {}, str(error))
    except ParameterError as error:
        return DesignResult(values, "invalid", {}, str(error))
    except Exception as error:  # noqa: BLE001  the task boundary: any failure is this design's, recorded
        line = traceback.format_exception_only(type(error), error)[-1].strip()
        return DesignResult(values, "error", {}, line)


@dataclasses.dataclass(frozen=True)
class DesignProblem:
    """Everything a worker needs to evaluate designs: picklable, and built once per study.

    Attributes:
        run: the base run config (trajectory, mode, samples).
        space: how a design's parameters follow from its variables.
        workspace: the grid of each design's workspace volume.
        optimize: the optimisation's margin and box, or None.
    """

    run: RunConfig
    space: DesignSpace
    workspace: WorkspaceSpec
    optimize: OptimizeSpec | None = None

    columns = None  # a record's metric columns: RECORD_METRICS (see DesignResult.record)

    @classmethod
    def from_study(cls, study: Study) -> DesignProblem:
        study.require("study", "sweep")
        return cls(study.run, study.space, study.workspace, study.optimize)

    def samples(self) -> PoseSamples:
        """The trajectory at the run's samples, as ``run`` samples it."""
        return self.run.trajectory.sample(sample_times(self.run.trajectory.duration, self.run.samples))

    def box_margin(self, params: Parameters) -> float:
        """The least margin over the required box's grid; inf without an [optimize] table."""
        if self.optimize is None:
            return math.inf
        return float(np.min(lean_margin(params, self.optimize.box_poses(), self.run.mode)))

    def constraints(self, params: Parameters) -> tuple[float, float]:
        """(least margin along the trajectory, least margin over the box): the optimiser's constraints.

        Kinematics only, and the very numbers :meth:`evaluate` reports.
        """
        margin, _ = pose_margin(params, self.samples().pose, self.run.mode)
        return float(np.min(margin)), self.box_margin(params)

    def workspace_volume(self, params: Parameters) -> float:
        """The volume of grid poses with margin >= the singular tolerance [m^2 rad]."""
        margin = lean_margin(params, self.workspace.poses(), self.run.mode)
        return float(np.mean(margin >= self.workspace.singular_tolerance) * self.workspace.volume)

    def evaluate(self, values: Mapping[str, float]) -> DesignResult:
        """Evaluate one design; never raises for a bad design, it records why instead."""
        values = {name: float(values[name]) for name in self.space.names}
        return evaluate_recorded(self._evaluate, values, (UnreachablePoseError,))

    def _evaluate(self, values: dict[str, float]) -> DesignResult:
        params = self.space.parameters(values)
        s = self.samples()
        margin, ind = pose_margin(params, s.pose, self.run.mode)
        k = int(np.argmin(margin))
        metrics: dict[str, float] = {"margin": float(margin[k]), "margin_time": float(s.t[k])}
        if self.optimize is not None:
            metrics["box_margin"] = self.box_margin(params)
        metrics["workspace_volume"] = self.workspace_volume(params)
        if not np.all(ind.reachable):
            return DesignResult(values, "unreachable", metrics, unreachable_message(params, ind, s.pose, s.t))
        metrics["min_conditioning"] = float(np.min(ind.conditioning))
        try:
            # A singularity crossed between samples would only show as a sampling-dependent torque spike.
            singularity.check_motion(s.t, ind)
        except SingularConfigurationError as error:
            # The margin is 0 where the motion meets the singularity, not the sampled minimum (issue 16).
            metrics["margin"], metrics["margin_time"] = 0.0, float(getattr(error, "interval", (metrics["margin_time"],))[0])
            return DesignResult(values, "singular", metrics, str(error))
        with quiet_model_notes():
            mech = rrc_rrs_mechanism(params)
        try:
            inverse = dynamics.driving_torques(mech, s, self.run.mode, threads=1)
        except SingularConfigurationError as error:
            return DesignResult(values, "singular", metrics, str(error))
        tau, omega = inverse.tau, inverse.motion.legs.theta_dot
        peak, rms, energy = analysis.peak_torque(tau), analysis.rms(tau), analysis.motor_energy(s.t, tau, omega)
        for i in range(3):
            metrics[f"peak_tau{i + 1}"], metrics[f"rms_tau{i + 1}"], metrics[f"energy{i + 1}"] = peak[i], rms[i], energy[i]
        metrics.update(peak_tau=float(peak.max()), energy=float(energy.sum()),
                       peak_power=float(analysis.peak_power(tau, omega).max()))  # fmt: skip
        return DesignResult(values, "ok", {m: float(v) for m, v in metrics.items()}, "")


RECORD_METRICS = (*METRICS[:1], "margin_time", "box_margin", *METRICS[1:])
"""The metric columns of a record, in order."""


@dataclasses.dataclass(frozen=True)
class DesignResult:
    """One evaluated design.

    Attributes:
        values: the design variables {name: value} [SI].
        status: one of :data:`STATUSES`.
        metrics: {name: value} of what could be computed, see :data:`RECORD_METRICS`:
            margin [-] (least along the trajectory) and margin_time [s] (where),
            box_margin [-] (least over the required box), min_conditioning [-],
            peak_tauI, rms_tauI [N m], energyI [J] (Eq. 29), peak_tau [N m] and
            energy [J] over the motors, peak_power [W], workspace_volume [m^2 rad].
        error: why the design failed, one line, or "".
    """

    values: dict[str, float]
    status: str
    metrics: dict[str, float]
    error: str

    def record(self, design_id: int, columns: tuple[str, ...] | None = None) -> dict[str, Any]:
        """A flat JSON-ready dict: id, the variables, status, every metric of ``columns``
        (default :data:`RECORD_METRICS`; None if not computed), error."""
        out: dict[str, Any] = {"id": int(design_id), **self.values, "status": self.status}
        out.update({m: self.metrics.get(m) for m in (RECORD_METRICS if columns is None else columns)})
        out["error"] = self.error
        return out

    def objective(self, weights: Mapping[str, float]) -> float:
        """sum(weight * metric); inf when a term is missing (the design failed)."""
        if self.status != "ok":
            return math.inf
        return float(sum(w * self.metrics[m] for m, w in weights.items()))
