"""Workspace and singularity maps of one design, per working mode, vectorised over a pose grid.

Every pose (x_p, z_p, gamma) of the grid gets a class (:data:`CLASSES`) and,
where it is reachable and regular (margin >= the singular tolerance):

- the conditioning index 1 / cond(J) of the homogeneous pose-to-actuator
  Jacobian (see :mod:`rrc_rrs_pin.rrc_rrs.singularity`) [-];
- the static gravity torques tau_g = G^T g(q) at rest [N m];
- the eigenvalues of J-hat = G^T M G (Eq. 25), ascending [kg m^2];
- the peak torque per motor under the acceleration envelope |x_ddot_j| <= a_j
  at rest [N m]. At v = 0 the torque is affine in x_ddot,
  tau = tau_g + A x_ddot, so its peak over the box is exactly
  |tau_g,i| + sum_j |A_ij| a_j; A's columns come from the inverse dynamics
  at x_ddot = e_j.

The signed singularity margin (see _evaluate) is computed at every pose.
"""

from __future__ import annotations

import dataclasses
import logging
from typing import Any

import numpy as np
from tqdm import tqdm

from ..errors import SingularConfigurationError
from ..rrc_rrs import dynamics, singularity
from ..rrc_rrs.model import Mechanism
from ..rrc_rrs.trajectory import PoseSamples, sample_times
from ..rrc_rrs.working_modes import WorkingMode
from ._evaluate import pose_margin, quiet_model_notes
from ._spec import Study, WorkspaceSpec

CLASSES = (
    "reachable", "leg 1 stretched", "leg 1 folded", "leg 2 stretched", "leg 2 folded",
    "leg 3 stretched", "leg 3 folded", "inverse-singular", "direct-singular",
)  # fmt: skip
"""Pose classes by code: 0 reachable and regular; 1-6 out of reach, naming the worst leg and how;
7 reachable but a leg within the singular tolerance of stretched or folded; 8 reachable but
|det Jx| / b4 within it (a direct singularity), when not also 7."""

REACHABLE, INVERSE_SINGULAR, DIRECT_SINGULAR = 0, 7, 8

log = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class PoseMap:
    """The map of N poses in one working mode.

    Attributes:
        poses: (x_p, z_p, gamma), shape (N, 3) [m, m, rad].
        mode: the working mode.
        klass: the class code of each pose (:data:`CLASSES`), shape (N,).
        margin: signed singularity margin, shape (N,) [-].
        conditioning: shape (N,) [-]; NaN where not reachable.
        knee_sine: sin(alpha_i - theta_i), shape (N, 3); NaN where a leg cannot reach.
        direct_det: det Jx / b4, shape (N,); NaN where not reachable.
        gravity_torque: tau_g, shape (N, 3) [N m]; NaN where not regular.
        inertia_eigenvalues: of J-hat, shape (N, 3) [kg m^2]; NaN where not regular.
        peak_torque: under the acceleration envelope, shape (N, 3) [N m]; NaN where not regular.
    """

    poses: np.ndarray
    mode: WorkingMode
    klass: np.ndarray
    margin: np.ndarray
    conditioning: np.ndarray
    knee_sine: np.ndarray
    direct_det: np.ndarray
    gravity_torque: np.ndarray
    inertia_eigenvalues: np.ndarray
    peak_torque: np.ndarray

    @property
    def regular(self) -> np.ndarray:
        """Reachable and farther than the tolerance from any singularity, shape (N,)."""
        return self.klass == REACHABLE


def classify(params, poses: np.ndarray, mode: WorkingMode, tolerance: float):
    """Class codes (:data:`CLASSES`), margins and indicators at each pose."""
    margin, ind = pose_margin(params, poses, mode)
    worst = np.argmin(ind.reach_margin, axis=1)
    stretched = ind.stretched[np.arange(len(poses)), worst]
    klass = np.where(ind.reachable, REACHABLE, 1 + 2 * worst + (~stretched).astype(int))
    with np.errstate(invalid="ignore"):
        inverse = ind.reachable & (np.min(np.abs(ind.knee_sine), axis=1) < tolerance)
        direct = ind.reachable & ~inverse & (np.abs(ind.direct_det) < tolerance)
    klass = np.where(inverse, INVERSE_SINGULAR, np.where(direct, DIRECT_SINGULAR, klass))
    return klass, margin, ind


def _at_rest(poses: np.ndarray, acceleration=None) -> PoseSamples:
    zero = np.zeros_like(poses)
    return PoseSamples(np.zeros(len(poses)), poses, zero, zero if acceleration is None else acceleration)


def pose_map(mech: Mechanism, poses: np.ndarray, mode: WorkingMode, spec: WorkspaceSpec, *, dynamics_too: bool = True) -> PoseMap:
    """Map N poses in one mode; the dynamic fields only at regular poses (and only with ``dynamics_too``)."""
    klass, margin, ind = classify(mech.params, poses, mode, spec.singular_tolerance)
    n = len(poses)
    gravity, eigen, peak = (np.full((n, 3), np.nan) for _ in range(3))
    regular = klass == REACHABLE
    if dynamics_too and np.any(regular):
        p = poses[regular]
        tau_g = dynamics.driving_torques(mech, _at_rest(p), mode).tau
        A = np.stack([dynamics.driving_torques(mech, _at_rest(p, np.tile(e, (len(p), 1))), mode).tau - tau_g
                      for e in np.eye(3)], axis=-1)  # fmt: skip
        gravity[regular] = tau_g
        peak[regular] = np.abs(tau_g) + np.abs(A) @ spec.acceleration
        eigen[regular] = np.linalg.eigvalsh(dynamics.generalized_inertia(mech, p, mode))
    return PoseMap(poses, mode, klass, margin, ind.conditioning, ind.knee_sine, ind.direct_det, gravity, eigen, peak)


@dataclasses.dataclass(frozen=True)
class WorkspaceResult:
    """The maps of every mode, their slices and the trajectory, and the JSON summary.

    Attributes:
        spec: the grid.
        grid: {mode name: map of the 3D grid}.
        slices: {mode name: [map of each x_p-z_p slice at spec.slices]}, each slice
            on the grid's x_p and z_p axes, x_p slowest.
        trajectory: the trajectory's poses (the run's sampling), shape (N, 3).
        trajectory_margin: {mode name: the signed margin along it, (N,)}.
        summary: the summary.json content.
    """

    spec: WorkspaceSpec
    grid: dict[str, PoseMap]
    slices: dict[str, list[PoseMap]]
    trajectory: np.ndarray
    times: np.ndarray
    trajectory_margin: dict[str, np.ndarray]
    summary: dict[str, Any]

    def arrays(self) -> dict[str, np.ndarray]:
        """The grid as named arrays for an NPZ, each reshaped to (nx, nz, ng[, 3])."""
        shape = self.spec.points
        out = dict(zip(("x_p", "z_p", "gamma"), self.spec.axes()))
        for name, m in self.grid.items():
            for field in ("klass", "margin", "conditioning", "direct_det"):
                out[f"{name}_{field}"] = getattr(m, field).reshape(shape)
            for field in ("knee_sine", "gravity_torque", "inertia_eigenvalues", "peak_torque"):
                out[f"{name}_{field}"] = getattr(m, field).reshape(*shape, 3)
        return out


def largest_centred_box(poses: np.ndarray, good: np.ndarray, centre: np.ndarray, bounds: np.ndarray) -> dict[str, Any]:
    """The largest box centre +- s h (h: the centre's distance to the grid's nearer bound) holding only good grid poses.

    With u_j = |p_j - c_j| / h_j, the box of scale s holds the poses with
    max_j u_j < s, so s* = min over bad poses of max_j u_j, capped at 1 (the
    grid's edge). It is resolved to the grid's spacing.
    """
    h = np.minimum(centre - bounds[:, 0], bounds[:, 1] - centre)
    if np.any(h <= 0):
        return {"centre": centre.tolist(), "half_width": [0.0, 0.0, 0.0], "scale": 0.0, "limited_by_grid": False}
    u = np.max(np.abs(poses - centre) / h, axis=1)
    scale = float(min(1.0, np.min(u[~good], initial=np.inf)))
    return {"centre": centre.tolist(), "half_width": (scale * h).tolist(), "scale": scale, "limited_by_grid": scale >= 1.0}


@dataclasses.dataclass(frozen=True)
class ModeTask:
    """The picklable task that maps one working mode: grid, slices, trajectory margin and the mode's summary."""

    __name__ = "map_working_mode"  # the dask task names' prefix

    study: Study

    def __call__(self, mode: WorkingMode) -> tuple[PoseMap, list[PoseMap], np.ndarray, dict[str, Any]]:
        from ..rrc_rrs.model import rrc_rrs_mechanism

        spec, run = self.study.workspace, self.study.run
        with quiet_model_notes():
            mech = rrc_rrs_mechanism(run.params)
        poses = spec.poses()
        x, z, _ = spec.axes()
        X, Z = np.meshgrid(x, z, indexing="ij")
        t = sample_times(run.trajectory.duration, run.samples)
        path = run.trajectory.sample(t).pose
        m = pose_map(mech, poses, mode, spec)
        slices = [pose_map(mech, np.column_stack([X.ravel(), Z.ravel(), np.full(X.size, g)]), mode, spec, dynamics_too=False)
                  for g in spec.slices]  # fmt: skip
        margin, ind = pose_margin(mech.params, path, mode)
        k = int(np.argmin(margin))
        crossing = None
        if np.all(ind.reachable):
            try:
                singularity.check_motion(t, ind)
            except SingularConfigurationError as error:  # met or crossed between samples: the least margin is 0
                crossing = {"kind": error.kind, "between": list(error.interval), "message": str(error)}
        cell = spec.volume / len(poses)
        counts = {name: int(np.sum(m.klass == code)) for code, name in enumerate(CLASSES)}
        reg = m.regular
        reachable = int(np.sum(np.isin(m.klass, (REACHABLE, INVERSE_SINGULAR, DIRECT_SINGULAR))))
        summary = {
            "reachable_volume": reachable * cell,
            "regular_volume": int(np.sum(reg)) * cell,
            "regular_fraction": float(np.mean(reg)),
            "classes": counts,
            "largest_centred_box": largest_centred_box(poses, reg, spec.centre, spec.bounds),
            "trajectory": {
                "reachable": bool(np.all(ind.reachable)),
                "min_margin": 0.0 if crossing else float(margin[k]),
                "min_margin_time": crossing["between"][0] if crossing else float(t[k]),
                "min_margin_pose": path[k].tolist(),
                "sampled_min_margin": float(margin[k]),
                "singularity_crossed": crossing,
                "min_conditioning": float(np.nanmin(ind.conditioning)) if np.any(ind.reachable) else None,
            },
            "max_peak_torque": np.nanmax(m.peak_torque, axis=0).tolist() if np.any(reg) else None,
            "max_gravity_torque": np.nanmax(np.abs(m.gravity_torque), axis=0).tolist() if np.any(reg) else None,
        }
        return m, slices, margin, summary


def workspace_maps(study: Study, executor, *, progress: bool = False) -> WorkspaceResult:
    """Map the study's base design over its grid, its slices and its trajectory, one task per working mode."""
    spec, run = study.workspace, study.run
    t = sample_times(run.trajectory.duration, run.samples)
    results = [None] * len(spec.modes)
    with tqdm(total=len(spec.modes), desc="working modes", unit="mode", disable=not progress, leave=False) as bar:
        for k, value in executor.map_unordered(ModeTask(study), spec.modes):
            results[k] = value
            bar.update(1)
    names = [mode.name for mode in spec.modes]
    summary = {
        "parameters": run.params.to_dict(),
        "working_mode_of_run": run.mode.name,
        "grid": {"x_p": spec.bounds[0].tolist(), "z_p": spec.bounds[1].tolist(), "gamma": spec.bounds[2].tolist(),
                 "points": list(spec.points), "box_volume": spec.volume, "cell_volume": spec.volume / len(spec.poses())},  # fmt: skip
        "units": {"volume": "m^2 rad", "margin": "-", "torque": "N m", "acceleration_envelope": "m/s^2, m/s^2, rad/s^2"},
        "singular_tolerance": spec.singular_tolerance,
        "acceleration_envelope": spec.acceleration.tolist(),
        "classes": list(CLASSES),
        "modes": {n: r[3] for n, r in zip(names, results)},
    }
    for n, r in zip(names, results):
        log.info("mode %s: %.1f %% of the grid regular", n, 100 * r[3]["regular_fraction"])
    return WorkspaceResult(spec, {n: r[0] for n, r in zip(names, results)}, {n: r[1] for n, r in zip(names, results)},
                           run.trajectory.sample(t).pose, t, {n: r[2] for n, r in zip(names, results)}, summary)  # fmt: skip
