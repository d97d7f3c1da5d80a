"""Robustness of one design to manufacturing tolerances: a seeded Monte-Carlo, each sample a dask task.

Each sample perturbs the toleranced parameters of the design, independently:
uniform in [-half_width, +half_width] or normal of standard deviation sigma
(the [robustness.tolerances] table), and is evaluated like any design. The
report gives, per figure of merit over the samples that evaluate, the mean,
standard deviation, extremes and 5th/95th percentiles, and the probability
of losing the margin: the share of samples that fail or whose least kappa
along the trajectory drops below the required margin ([optimize] margin, or
the workspace's singular tolerance without an [optimize] table).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ._sweep import EvaluateTask
from ._template_design import TemplateProblem
from ._template_spec import TemplateStudy, metric_sense


def perturbed_designs(study: TemplateStudy) -> list[dict[str, float]]:
    """The Monte-Carlo samples' parameter values, seeded."""
    spec = study.robustness
    rng = np.random.default_rng(spec.seed)
    designs = []
    for _ in range(spec.samples):
        values = dict(spec.design)
        for name, tol in spec.tolerances.items():
            noise = rng.uniform(-tol.width, tol.width) if tol.distribution == "uniform" else rng.normal(0.0, tol.width)
            values[name] = float(spec.design[name] + noise)
        designs.append(values)
    return designs


@dataclasses.dataclass(frozen=True)
class RobustnessResult:
    """The samples' records, the nominal design's and the report (robustness.json)."""

    records: list[dict[str, Any]]
    nominal: dict[str, Any]
    report: dict[str, Any]


def run_robustness(study: TemplateStudy, executor, *, progress: bool = True) -> RobustnessResult:
    """Evaluate the nominal design and its perturbed samples; summarise the spread and the margin risk."""
    from tqdm import tqdm

    study.require("robustness", "robustness")
    problem = TemplateProblem(study)
    problem.check()
    spec = study.robustness
    nominal = problem.evaluate(spec.design).record(-1, problem.columns)
    designs = perturbed_designs(study)
    records = [None] * len(designs)
    with tqdm(total=len(designs), desc="samples", unit="sample", disable=not progress, leave=False) as bar:
        for k, record in executor.map_unordered(EvaluateTask(problem), list(enumerate(designs))):
            records[k] = record
            bar.update(1)
    required = study.optimize.margin if study.optimize is not None else study.workspace.singular_tolerance
    ok = [r for r in records if r["status"] == "ok"]
    spread = {}
    for metric in (m for m in problem.columns if metric_sense(m)):
        values = np.array([r[metric] for r in ok if r.get(metric) is not None], dtype=float)
        if values.size:
            spread[metric] = {"nominal": nominal.get(metric), "mean": float(values.mean()), "std": float(values.std(ddof=1)) if values.size > 1 else 0.0,
                              "min": float(values.min()), "max": float(values.max()),
                              "p05": float(np.percentile(values, 5)), "p95": float(np.percentile(values, 95))}  # fmt: skip
    lost = sum(r["status"] != "ok" or r["margin"] < required for r in records)
    report = {
        "study": str(study.path),
        "design": spec.design,
        "tolerances": {n: {"distribution": t.distribution, ("half_width" if t.distribution == "uniform" else "sigma"): t.width}
                       for n, t in spec.tolerances.items()},  # fmt: skip
        "samples": spec.samples,
        "seed": spec.seed,
        "required_margin": required,
        "probability_margin_lost": lost / len(records),
        "status": {s: sum(r["status"] == s for r in records) for s in sorted({r["status"] for r in records})},
        "nominal": {"status": nominal["status"], "error": nominal["error"]},
        "spread": spread,
    }
    return RobustnessResult(records, nominal, report)
