"""Multi-objective dimensional synthesis of a template: NSGA-II (pymoo), each design a dask task, resumable.

    minimise    (f_1(design), ..., f_k(design))     each objective a metric, "max" ones negated
    subject to  kappa along the trajectory        >= margin
                kappa over the task box's grid     >= margin   (every box pose reachable)
                peak |tau| of every actuator       <= torque_limit
                sum_j c_ij design_j                <= upper_i  (each [[optimize.linear]])
                low <= design variables <= high

pymoo's NSGA-II handles the constraints by constraint domination (a feasible
design beats an infeasible one; two infeasible ones compare by their total
violation), which needs no penalty weights. It is driven ask-and-tell: each
generation's population goes to the workers as one batch of tasks, and every
finished design is appended to ``results.jsonl`` at once. The optimiser is
seeded, so a re-run in the same folder asks for the same designs and finds
them there: an interrupted optimisation resumes where it stopped.

The Pareto set is taken over every design evaluated (not only the last
population): the feasible designs that no other feasible design dominates.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from ._evaluate import DesignResult
from ._spec import StudyError
from ._sweep import EvaluateTask, ResultStore, _check_folder
from ._template_design import TemplateProblem
from ._template_spec import GRID_COUNT_METRICS, NOT_DIFFERENTIABLE, TemplateStudy

SENSITIVITY_STEP = 1e-3
"""The central-difference step of the sensitivity table, as a fraction of each variable's range [-]."""


def result_of(record: dict[str, Any], names: tuple[str, ...], columns: tuple[str, ...]) -> DesignResult:
    """A DesignResult back from its record."""
    metrics = {m: record[m] for m in columns if record.get(m) is not None}
    return DesignResult({n: record[n] for n in names}, record["status"], metrics, record.get("error", ""))


def dominates(a: np.ndarray, b: np.ndarray) -> bool:
    """a is no worse than b in every objective (to minimise) and better in one."""
    return bool(np.all(a <= b) and np.any(a < b))


def non_dominated(F: np.ndarray) -> np.ndarray:
    """Indices of the rows of F (N, k) that no other row dominates; duplicates keep their first."""
    keep = []
    for i in range(len(F)):
        if any(dominates(F[j], F[i]) or (j < i and np.array_equal(F[j], F[i])) for j in range(len(F)) if j != i):
            continue
        keep.append(i)
    return np.array(keep, dtype=int)


@dataclasses.dataclass(frozen=True)
class ParetoResult:
    """The outcome of a multi-objective optimisation.

    Attributes:
        records: every design evaluated, by id.
        pareto: the Pareto designs' records, sorted by the first objective.
        chosen: the Pareto design nearest the ideal point in objectives scaled to [0, 1] (the knee).
        sensitivity: {objective: {variable: d objective / d variable}} at the chosen design; for a
            grid-counted volume, :data:`NOT_DIFFERENTIABLE` instead of a number.
        evaluated: designs evaluated by this run (the rest were found in the folder).
        report: the summary.json content.
    """

    records: list[dict[str, Any]]
    pareto: list[dict[str, Any]]
    chosen: dict[str, Any]
    sensitivity: dict[str, dict[str, float | str]]
    evaluated: int
    report: dict[str, Any]


def _key(values: np.ndarray) -> tuple[float, ...]:
    return tuple(float(v) for v in values)


def _sensitivity(problem: TemplateProblem, executor, chosen: dict[str, Any]) -> dict[str, dict[str, float | str]]:
    """Central (one-sided at a bound) differences of each objective metric per design variable at the chosen design.

    A grid-counted volume (GRID_COUNT_METRICS) changes only when a grid pose changes class, so its
    difference at a small step is 0 almost everywhere and a jump elsewhere, never its slope: its entry
    is NOT_DIFFERENTIABLE. No design is evaluated when every objective is one.
    """
    space, senses = problem.study.space, problem.study.optimize.senses
    smooth = [m for m in senses if m not in GRID_COUNT_METRICS]
    if not smooth:
        return {m: {n: NOT_DIFFERENTIABLE for n in space.names} for m in senses}
    base = {n: chosen[n] for n in space.names}
    items, steps = [], {}
    for name, (low, high) in space.bounds.items():
        h = SENSITIVITY_STEP * (high - low)
        up, down = min(base[name] + h, high), max(base[name] - h, low)
        steps[name] = (up, down)
        items += [(len(items), {**base, name: up}), (len(items) + 1, {**base, name: down})]
    records = dict(executor.map_unordered(EvaluateTask(problem), items))
    table: dict[str, dict[str, float | str]] = {m: {n: NOT_DIFFERENTIABLE for n in space.names} for m in senses}
    for k, name in enumerate(space.names):
        plus, minus = records[2 * k], records[2 * k + 1]
        up, down = steps[name]
        for metric in smooth:
            ok = plus["status"] == minus["status"] == "ok"
            table[metric][name] = (plus[metric] - minus[metric]) / (up - down) if ok else math.nan
    return table


def run_pareto(study: TemplateStudy, out: Path, executor, *, progress: bool = True) -> ParetoResult:
    """Run NSGA-II on the study's design space; every design a task; the Pareto set of all designs evaluated.

    Raises:
        StudyError: the folder holds another study's results, or no design is feasible (an empty Pareto set).
    """
    try:
        from pymoo.algorithms.moo.nsga2 import NSGA2
        from pymoo.core.evaluator import Evaluator
        from pymoo.core.problem import Problem
        from pymoo.operators.sampling.lhs import LHS
        from pymoo.problems.static import StaticProblem
    except ModuleNotFoundError as error:
        raise StudyError(f"a Pareto optimisation needs pymoo, which is not installed ({error}): pip install 'rrc_rrs_pin[study]'") from None

    study.require("study", "optimize")
    study.require("optimize", "optimize")
    problem = TemplateProblem(study)
    problem.check()
    spec, names = study.optimize, study.space.names
    low = np.array([study.space.bounds[n][0] for n in names])
    high = np.array([study.space.bounds[n][1] for n in names])
    constraints = 3 + len(spec.linear)
    moo = Problem(n_var=len(names), n_obj=len(spec.senses), n_ieq_constr=constraints, xl=low, xu=high)
    algorithm = NSGA2(pop_size=spec.population, sampling=LHS(), eliminate_duplicates=True)
    algorithm.setup(moo, termination=("n_gen", spec.generations), seed=spec.seed, verbose=False)
    fresh = not out.exists()
    from ..outputs import ensure_directory

    ensure_directory(out)
    _check_folder(out, study, [])
    store = ResultStore(out, names, problem.columns)
    records = {r["id"]: r for r in store.load()}
    cache = {_key([r[n] for n in names]): r for r in records.values()}
    evaluated = 0
    with tqdm(total=spec.generations, desc="generations", unit="gen", disable=not progress, leave=False) as bar:
        while algorithm.has_next():
            population = algorithm.ask()
            X = population.get("X")
            todo, seen = [], set()
            for x in X:
                key = _key(x)
                if key not in cache and key not in seen:
                    seen.add(key)
                    todo.append((len(records) + len(todo), dict(zip(names, key))))
            for _, record in executor.map_unordered(EvaluateTask(problem), todo):
                store.append(record)
                records[record["id"]] = record
                cache[_key([record[n] for n in names])] = record
            evaluated += len(todo)
            results = [result_of(cache[_key(x)], names, problem.columns) for x in X]
            F = np.array([problem.objectives(r) if r.status == "ok" else np.zeros(len(spec.senses)) for r in results])
            G = np.array([problem.feasibility(r) for r in results])
            Evaluator().eval(StaticProblem(moo, F=F, G=G), population)
            algorithm.tell(infills=population)
            bar.update(1)
    ordered = [records[k] for k in sorted(records)]
    results = [result_of(r, names, problem.columns) for r in ordered]
    feasible = [k for k, r in enumerate(results) if r.status == "ok" and np.all(problem.feasibility(r) <= 0)]
    if not feasible:
        if fresh:  # write nothing: the folder and its results were this run's own
            for path in (store.jsonl, store.csv, out / "study.json"):
                path.unlink(missing_ok=True)
            out.rmdir()
        raise StudyError(
            f"{study.path} [optimize]: the Pareto set is empty: none of the {len(ordered)} designs evaluated keeps margin >= "
            f"{spec.margin:g} along the trajectory and over the box{', peak |tau| <= %g' % spec.torque_limit if math.isfinite(spec.torque_limit) else ''}"
            " and the linear constraints; lower the margin, shrink the box, or widen [study.bounds]"
        )
    F = np.array([problem.objectives(results[k]) for k in feasible])
    front = [feasible[i] for i in non_dominated(F)]
    front.sort(key=lambda k: problem.objectives(results[k])[0])
    pareto = [ordered[k] for k in front]
    Fp = np.array([problem.objectives(results[k]) for k in front])
    span = np.where(np.ptp(Fp, axis=0) > 0, np.ptp(Fp, axis=0), 1.0)
    knee = int(np.argmin(np.linalg.norm((Fp - Fp.min(axis=0)) / span, axis=1)))
    chosen = pareto[knee]
    sensitivity = _sensitivity(problem, executor, chosen)
    report = {
        "study": str(study.path),
        "template": str(study.template.path),
        "mode": study.mode,
        "objectives": spec.senses,
        "constraints": {"margin": spec.margin, "box_centre": spec.box_centre.tolist(), "box_half_width": spec.box_half_width.tolist(),
                        "box_points": spec.box_points, "torque_limit": spec.torque_limit if math.isfinite(spec.torque_limit) else None,
                        "linear": [{"coefficients": c, "upper": u} for c, u in spec.linear]},  # fmt: skip
        "optimizer": {"method": "pymoo NSGA2 (constraint domination)", "population": spec.population,
                      "generations": spec.generations, "seed": spec.seed},  # fmt: skip
        "designs": len(ordered),
        "feasible": len(feasible),
        "evaluated_now": evaluated,
        "status": {s: sum(r["status"] == s for r in ordered) for s in sorted({r["status"] for r in ordered})},
        "pareto": [{"id": r["id"], **{n: r[n] for n in names}, **{m: r[m] for m in spec.senses}} for r in pareto],
        "chosen": {"id": chosen["id"], "rule": "nearest the ideal point, objectives scaled to [0, 1] over the Pareto set"},
        "sensitivity": {"design": {n: chosen[n] for n in names}, "step_fraction": SENSITIVITY_STEP, "d_objective_d_variable": sensitivity},
    }
    return ParetoResult(ordered, pareto, chosen, sensitivity, evaluated, report)


def design_config(study: TemplateStudy, record: dict[str, Any]) -> dict[str, Any]:
    """A Pareto design as a ready-to-run study file's tables: the study's, with the design's every parameter."""
    data = {k: (dict(v) if isinstance(v, dict) else v) for k, v in study.data.items()}
    names = study.space.names
    data["mechanism"] = {**data["mechanism"], "parameters": {**study.base, **{n: float(record[n]) for n in names}}}
    return data
