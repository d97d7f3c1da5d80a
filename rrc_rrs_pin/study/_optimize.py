"""Dimension optimisation by scipy's differential evolution, its population evaluated on dask.

minimise    objective(design) = sum_k w_k metric_k(design)          (torques, energy, ...)
subject to  margin along the trajectory        >= m_req
            margin over the required box's grid >= m_req
            low <= design variables <= high

The constraints are kinematic (closed form, :mod:`rrc_rrs_pin.rrc_rrs.singularity`),
cheap enough for scipy to evaluate them in this process; the objective needs
the inverse dynamics, so each generation's feasible trial designs go to the
workers as one batch through differential_evolution's ``workers`` map.
scipy evaluates the constraints first and the objective only where they
hold, so no worker time is spent on infeasible designs.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
from scipy.optimize import NonlinearConstraint, differential_evolution
from tqdm import tqdm

from ..rrc_rrs.config import RunConfig
from ._evaluate import DesignProblem, DesignResult
from ._spec import Study

@dataclasses.dataclass(frozen=True)
class ObjectiveTask:
    """The picklable objective a worker runs: design variables (d,) -> objective (inf if the design fails)."""

    __name__ = "design_objective"  # the dask task names' prefix

    problem: DesignProblem

    def __call__(self, x: np.ndarray) -> float:
        values = dict(zip(self.problem.space.names, map(float, x)))
        return self.problem.evaluate(values).objective(self.problem.optimize.weights)


@dataclasses.dataclass(frozen=True)
class OptimizeResult:
    """The optimiser's outcome.

    Attributes:
        best: the best design, re-evaluated in full.
        base: the base (the paper's) design, evaluated alike.
        objective, base_objective: their objectives.
        config: the best design's run config.
        report: the best.json content.
    """

    best: DesignResult
    base: DesignResult
    objective: float
    base_objective: float
    config: RunConfig
    report: dict[str, Any]


def _constraints(problem: DesignProblem, x: np.ndarray) -> np.ndarray:
    from ..errors import ParameterError

    try:
        params = problem.space.parameters(dict(zip(problem.space.names, map(float, x))))
    except ParameterError:
        return np.array([-1.0, -1.0])  # a design Parameters refuses (a leg that cannot assemble) is infeasible
    return np.array(problem.constraints(params))


def run_optimize(study: Study, executor, *, progress: bool = True) -> OptimizeResult:
    """Run differential evolution on the study's design space; evaluate the best and the base design in full."""
    study.require("study", "optimize")
    study.require("optimize", "optimize")
    problem = DesignProblem.from_study(study)
    spec, names = study.optimize, study.space.names
    bounds = [study.space.bounds[n] for n in names]
    constraint = NonlinearConstraint(lambda x: _constraints(problem, x), spec.margin, np.inf)
    history: list[dict[str, float]] = []
    bar = tqdm(total=spec.maxiter, desc="generations", unit="gen", disable=not progress, leave=False)

    def callback(intermediate_result) -> None:
        history.append({"generation": len(history) + 1, "objective": float(intermediate_result.fun)})
        bar.update(1)
        bar.set_postfix_str(f"best {spec.objective_text} = {intermediate_result.fun:.6g}")

    with bar:
        result = differential_evolution(
            ObjectiveTask(problem), bounds, constraints=constraint, popsize=spec.popsize, maxiter=spec.maxiter,
            tol=spec.tol, seed=spec.seed, polish=False, updating="deferred", workers=executor.map, callback=callback,
            init="latinhypercube",
        )  # fmt: skip
    best = problem.evaluate(dict(zip(names, map(float, result.x))))
    base_values = {n: getattr(study.run.params, n) for n in names}
    base = problem.evaluate(base_values)
    objective = best.objective(spec.weights)
    feasible = best.status == "ok" and min(best.metrics["margin"], best.metrics["box_margin"]) >= spec.margin
    if not (feasible and math.isfinite(result.fun)):
        from ._spec import StudyError

        raise StudyError(
            f"no feasible design found in {result.nfev} evaluations ({result.message}); "
            f"lower [optimize] margin = {spec.margin:g}, shrink the box, or widen [study.bounds]"
        )
    params = study.space.parameters(best.values)
    config = RunConfig(params, study.run.trajectory, study.run.mode, study.run.samples)
    report = {
        "study": str(study.path),
        "objective": spec.objective_text,
        "weights": spec.weights,
        "constraints": {"margin": spec.margin, "box_centre": spec.box_centre.tolist(),
                        "box_half_width": spec.box_half_width.tolist(), "box_points": spec.box_points},  # fmt: skip
        "best": {"objective": objective, "values": best.values, "metrics": best.metrics, "parameters": params.to_dict()},
        "base": {"objective": base.objective(spec.weights), "values": base_values, "metrics": base.metrics,
                 "status": base.status, "error": base.error,
                 "feasible": base.status == "ok" and base.metrics["margin"] >= spec.margin and base.metrics["box_margin"] >= spec.margin},  # fmt: skip
        "optimizer": {"method": "scipy.optimize.differential_evolution", "nfev": int(result.nfev), "nit": int(result.nit),
                      "message": str(result.message), "success": bool(result.success), "fun": float(result.fun),
                      "popsize": spec.popsize, "maxiter": spec.maxiter, "seed": spec.seed, "history": history},  # fmt: skip
        "working_mode": study.run.mode.name,
    }
    return OptimizeResult(best, base, objective, base.objective(spec.weights), config, report)
