"""One design of a template on its trajectory: margin, torques, energy, power and workspace, by the generic layer.

A design is a set of template parameter values. Its evaluation:

1. the mechanism of those values (the template's URDF, closures and mass rule);
2. the home pose assembled from the mode's guess (out of reach: status "unreachable");
3. the trajectory: each sample assembled from the previous one (inverse
   kinematics by assembly in task space, or assembly at theta in joint space),
   its margin kappa at every sample, and a singularity crossed between two
   samples located and named (status "singular", margin 0: never a sampled
   positive value);
4. the torques by the batched generic inverse dynamics
   (:func:`rrc_rrs_pin.closedloop.batched_inverse_dynamics` along the samples'
   Motion, in the design's own DynamicsWorkspace),
   and from them peak and RMS |tau|, the energy (Eq. 29: integral of |tau
   theta_dot|) and the peak power, as ``python -m rrc_rrs_pin.run`` reports
   them for the 2-RRC/1-RRS;
5. the workspace: the volume of regular grid poses (kappa >= the singular
   tolerance) and of reachable ones, each the fraction of the grid times the
   grid box's volume; and the least kappa over the optimisation's task box,
   -1 when a box pose is out of reach.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import pinocchio as pin

from .. import closedloop
from ..closedloop._task import TaskKinematics
from ..closedloop._trajectory import Cycloid, task_motion
from ..closedloop._workspace import REGULAR, UNREACHABLE, Branch, TaskMapper, grid_axes, motion_margin, task_map
from ..errors import ClosureError, ParameterError
from ..rrc_rrs import analysis
from ._evaluate import DesignResult, evaluate_recorded
from ._spec import StudyError
from ._template_spec import TemplateStudy, template_metrics

UNREACHABLE_BOX_MARGIN = -1.0
"""The box margin of a design that cannot reach a pose of the box: below any required margin [-]."""


def trajectory_dynamics(mech, q: np.ndarray, v: np.ndarray, a: np.ndarray, workspace: closedloop.DynamicsWorkspace | None = None,
                        J: np.ndarray | None = None, bases: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:  # fmt: skip
    """Actuator torques (N, na) [N m or N] of a consistent motion (q, v, a): the one seam to the batched generic inverse dynamics.

    The samples' closure Jacobians give G and the internal modes in one stacked
    SVD (``actuation_bases``); one batched rnea then gives the torques (and
    corrects a along the modes, which task_rates leaves at minimum norm, not
    at the modes' dynamics). The same torques as the per-sample
    ``closedloop.inverse_dynamics``, at a fraction of its cost.

    Args:
        mech: the mechanism.
        q, v, a: shape (N, nq), (N, nv), (N, nv), consistent with the closures (e.g. a TaskMotion).
        workspace: the design's pools (default: built for this call).
        J: the closure Jacobians at q, shape (N, m, nv), when known (the margin's assembly has them).
        bases: ``actuation_bases(mech, J)`` when known (``MotionMargin.bases``).
    """
    if J is None:
        data = mech.create_data()
        J = np.array([closedloop.closure_jacobian(mech, data, qk) for qk in q])
    G, N = closedloop.actuation_bases(mech, J) if bases is None else bases
    motion = closedloop.Motion(q, v, a, G, modes=N if N.shape[2] else None, J=J)
    return closedloop.batched_inverse_dynamics(mech, motion, workspace=workspace).tau


HOME_STEPS = 8
"""Continuation steps from the guess's own pose to the home pose: each a short move, so the branch holds."""


def reach_home(kin: TaskKinematics, guess: np.ndarray, home: np.ndarray) -> np.ndarray:
    """The assembly with the end frame at ``home``, by continuation from the guess.

    The guess is first closed with its actuators held (or, failing that, with
    every joint free); the end frame is then moved to ``home`` along a straight
    line in HOME_STEPS assemblies, each from the last.

    Raises:
        ClosureError: the guess does not close, or the home pose is out of reach.
    """
    mech = kin.mech
    try:
        q = closedloop.assemble(mech, guess[mech.actuated_q], guess).q
    except ClosureError:
        q = closedloop.project_configuration(mech, guess).q
    start = kin.coordinates(q)
    for s in np.linspace(0.0, 1.0, HOME_STEPS + 1)[1:]:
        q = kin.solve(start + s * (np.asarray(home) - start), q).q
    return q


@dataclasses.dataclass(frozen=True)
class DesignMechanism:
    """A design's mechanism with its task bound, its home pose assembled on the mode's branch, and its dynamics pools.

    Attributes:
        mech: the mechanism.
        mapper: its task, mode and home assembly.
        workspace: the batched dynamics' pools, built once per design (one thread: a study parallelises over designs).
    """

    mech: Any
    mapper: TaskMapper
    workspace: closedloop.DynamicsWorkspace

    @property
    def kin(self) -> TaskKinematics:
        return self.mapper.kin


@dataclasses.dataclass(frozen=True)
class TemplateProblem:
    """Everything a worker needs to evaluate designs of a template study: picklable.

    Attributes:
        study: the parsed study.
    """

    study: TemplateStudy

    @property
    def names(self) -> tuple[str, ...]:
        """The design variables (the [study.bounds] parameters, or none)."""
        return self.study.space.names if self.study.space is not None else ()

    @property
    def columns(self) -> tuple[str, ...]:
        """The metric columns of a record."""
        return template_metrics(self.actuators)

    @property
    def actuators(self) -> int:
        from ..closedloop._spec import ClosureSpec

        return len(ClosureSpec.from_file(self.study.template.closures).actuated)

    def parameters(self, values: Mapping[str, float]) -> dict[str, float]:
        """The design's every parameter: the base design with ``values``."""
        return {**self.study.base, **{n: float(v) for n, v in values.items()}}

    def build(self, values: Mapping[str, float]) -> DesignMechanism:
        """The design's mechanism and home assembly.

        Raises:
            ParameterError: a parameter outside the template's bounds, or a task frame not in the model.
            ClosureError: the home pose is out of reach.
        """
        study = self.study
        mech = study.template.load(self.parameters(values))
        guess = pin.neutral(mech.model)
        branch = Branch(study.mode, study.guess) if study.guess else None
        if branch is not None:
            idx, value = branch.bind(mech)
            guess[idx] = value
        kin = TaskKinematics(mech, study.task)
        mapper = TaskMapper(mech, study.task, reach_home(kin, guess, study.home), branch)
        return DesignMechanism(mech, mapper, closedloop.DynamicsWorkspace(mech, threads=1))

    def check(self) -> None:
        """The base design's task is usable: its frame exists and the actuators control its coordinates.

        Raises:
            StudyError: naming the file, the key and the value.
        """
        source = f"{self.study.path} [task]"
        try:
            design = self.build({})
        except ParameterError as error:
            raise StudyError(f"{source} frame = {self.study.task.frame!r}: {error}") from None
        except ClosureError as error:
            held = f" with held {self.study.task.held}" if self.study.task.held else ""
            raise StudyError(f"{source} home = {self.study.home.tolist()}: the base design cannot reach it{held} ({error})") from None
        try:
            design.kin.check_controlled(design.mapper.home)
        except ParameterError as error:
            raise StudyError(f"{source} coordinates = {list(self.study.task.coordinates)}: {error}") from None
        try:
            design.kin.check_held(design.mapper.home)
        except ParameterError as error:
            raise StudyError(f"{source} held = {self.study.task.held}: {error}") from None

    def evaluate(self, values: Mapping[str, float]) -> DesignResult:
        """Evaluate one design; never raises for a bad design, it records why instead."""
        return evaluate_recorded(self._evaluate, {name: float(v) for name, v in values.items()}, (ClosureError,))

    def workspace_map(self, design: DesignMechanism):
        """The map of the study's grid for this design."""
        grid = self.study.workspace
        return task_map(design.mapper, grid_axes(grid.bounds, grid.points), grid.singular_tolerance)

    def box_margin(self, design: DesignMechanism) -> float:
        """The least kappa over the optimisation's box grid (:data:`UNREACHABLE_BOX_MARGIN` if a pose is out of reach)."""
        spec = self.study.optimize
        if spec is None:
            return math.inf
        bounds = np.column_stack([spec.box_centre - spec.box_half_width, spec.box_centre + spec.box_half_width])
        points = [spec.box_points if h > 0 else 1 for h in spec.box_half_width]
        m = task_map(design.mapper, grid_axes(bounds, points), 0.0)
        return UNREACHABLE_BOX_MARGIN if np.any(m.klass == UNREACHABLE) else float(np.min(m.conditioning))

    def _evaluate(self, values: dict[str, float]) -> DesignResult:
        study = self.study
        design = self.build(values)
        metrics: dict[str, float] = {}
        grid = study.workspace
        m = self.workspace_map(design)
        metrics["workspace_volume"] = float(np.mean(m.klass == REGULAR) * grid.volume)
        metrics["reachable_volume"] = float(np.mean(m.klass != UNREACHABLE) * grid.volume)
        if study.optimize is not None:
            metrics["box_margin"] = self.box_margin(design)
        spec = study.trajectory
        t = np.linspace(0.0, spec.duration, spec.samples)
        path = Cycloid(spec.start, spec.end, spec.duration)
        if spec.space == "task":
            motion = motion_margin(design.mapper, path, t, design.mapper.home)
            margin, crossing = motion.margin, motion.crossing
            if crossing is None:
                tm = task_motion(design.kin, path, t, design.mapper.home, q=motion.q, jacobians=motion.jacobians)
                q, v, a, omega = tm.q, tm.v, tm.a, tm.theta_dot
                J, bases = motion.jacobians[:, : design.mech.constraint_rows], motion.bases
        else:
            theta, theta_dot, theta_ddot = path.sample(t)
            joint = closedloop.trajectory_inverse_dynamics(design.mech, theta, theta_dot, theta_ddot, design.mapper.home,
                                                           workspace=design.workspace)  # fmt: skip
            indices = [design.kin.indices(qk, gains=False) for qk in joint.q]
            margin = np.array([i.conditioning for i in indices])
            orientation = np.array([i.orientation for i in indices])
            flips = np.flatnonzero(orientation[:-1] * orientation[1:] < 0)
            crossing = None
            if len(flips):
                k = int(flips[0])
                nearer = joint.q[k] if indices[k].conditioning < indices[k + 1].conditioning else joint.q[k + 1]
                crossing = {"kind": design.kin.indices(nearer).kind(design.mapper.reference), "time": float(0.5 * (t[k] + t[k + 1])),
                            "between": [float(t[k]), float(t[k + 1])]}  # fmt: skip
            q, v, a, omega, tau = joint.q, joint.v, joint.a, theta_dot, joint.tau  # already batched
        k = int(np.argmin(margin))
        metrics["margin"] = 0.0 if crossing is not None else float(margin[k])
        metrics["margin_time"] = float(crossing["time"]) if crossing is not None else float(t[k])
        if crossing is not None:
            message = (f"the trajectory crosses a {crossing['kind']} singularity at t = {crossing['time']:.6g} s "
                       f"(between samples at {crossing['between'][0]:.6g} and {crossing['between'][1]:.6g} s)")  # fmt: skip
            return DesignResult(values, "singular", metrics, message)
        if spec.space == "task":
            tau = trajectory_dynamics(design.mech, q, v, a, design.workspace, J=J, bases=bases)
        peak, rms, energy = analysis.peak_torque(tau), analysis.rms(tau), analysis.motor_energy(t, tau, omega)
        for i in range(tau.shape[1]):
            metrics[f"peak_tau{i + 1}"], metrics[f"rms_tau{i + 1}"], metrics[f"energy{i + 1}"] = peak[i], rms[i], energy[i]
        metrics.update(peak_tau=float(peak.max()), energy=float(energy.sum()), peak_power=float(analysis.peak_power(tau, omega).max()))
        return DesignResult(values, "ok", {name: float(value) for name, value in metrics.items()}, "")

    def feasibility(self, result: DesignResult) -> np.ndarray:
        """The constraint values g <= 0 of an evaluated design (NSGA-II's): margin, box, torque, linear.

        A failed design gets its margin constraint at the required margin plus one (infeasible, worse than any
        evaluated design's).
        """
        spec = self.study.optimize
        g = []
        if result.status == "ok":
            g.append(spec.margin - result.metrics["margin"])
            g.append(spec.margin - result.metrics.get("box_margin", math.inf))
            g.append(result.metrics["peak_tau"] - spec.torque_limit if math.isfinite(spec.torque_limit) else -1.0)
        else:
            margin = result.metrics.get("margin", 0.0)
            g += [spec.margin + 1.0 - margin, 1.0, 1.0]
        for coefficients, upper in spec.linear:
            g.append(sum(c * result.values.get(n, self.study.base[n]) for n, c in coefficients.items()) - upper)
        return np.array(g, dtype=float)

    def objectives(self, result: DesignResult) -> np.ndarray:
        """The objective vector to minimise (a "max" objective negated); inf for a failed design."""
        senses = self.study.optimize.senses
        if result.status != "ok":
            return np.full(len(senses), np.inf)
        return np.array([result.metrics[m] if s == "min" else -result.metrics[m] for m, s in senses.items()])
