"""Design sweeps: a grid or a Latin hypercube of designs, evaluated as dask tasks, saved as they arrive.

Outputs in the study's folder:

- ``results.jsonl`` and ``results.csv``: one line per finished design, appended
  (and fsynced) the moment its result arrives, so an interrupted sweep keeps
  every design already finished. A re-run of the same study in the same
  folder reads them back, drops a line cut short by the interruption, and
  evaluates only the designs still missing.
- ``study.json``: the study's fingerprint, so that a folder is never resumed
  with another study's designs.
- ``summary.json`` and ``pareto.png``, written atomically once every design
  is in: counts per status, the best design per figure, and the Pareto front
  of peak |tau| against workspace volume.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import itertools
import json
import logging
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import qmc
from tqdm import tqdm

from ..outputs import ensure_directory, write_json
from ._evaluate import RECORD_METRICS, STATUSES, DesignProblem
from ._spec import DesignSpace, Study, StudyError

RESULTS_JSONL = "results.jsonl"
RESULTS_CSV = "results.csv"
STUDY_JSON = "study.json"

log = logging.getLogger(__name__)


def design_points(space: DesignSpace) -> list[dict[str, float]]:
    """The sweep's designs: a full grid of ``levels`` values per variable, or a scrambled, seeded Latin hypercube."""
    low = np.array([b[0] for b in space.bounds.values()])
    high = np.array([b[1] for b in space.bounds.values()])
    if space.method == "grid":
        axes = [np.linspace(lo, hi, space.levels) for lo, hi in zip(low, high)]
        unit = np.array(list(itertools.product(*axes)))
    else:
        sampler = qmc.LatinHypercube(d=len(low), seed=np.random.default_rng(space.seed))
        unit = qmc.scale(sampler.random(space.designs), low, high)
    return [dict(zip(space.names, map(float, row))) for row in unit]


@dataclasses.dataclass(frozen=True)
class EvaluateTask:
    """The picklable task a worker runs: (design id, variables) -> the design's record."""

    __name__ = "evaluate_design"  # the dask task names' prefix

    problem: DesignProblem

    def __call__(self, item: tuple[int, dict[str, float]]) -> dict[str, Any]:
        design_id, values = item
        return self.problem.evaluate(values).record(design_id, self.problem.columns)


class ResultStore:
    """The append-only results of one sweep folder (``results.jsonl`` and its CSV mirror)."""

    def __init__(self, out: Path, names: tuple[str, ...], metrics: tuple[str, ...] | None = None):
        self.out = out
        self.columns = ("id", *names, "status", *(RECORD_METRICS if metrics is None else metrics), "error")

    @property
    def jsonl(self) -> Path:
        return self.out / RESULTS_JSONL

    @property
    def csv(self) -> Path:
        return self.out / RESULTS_CSV

    def load(self) -> list[dict[str, Any]]:
        """The complete records already saved; a last line cut short is dropped and both files rewritten without it."""
        if not self.jsonl.exists():
            self._rewrite([])
            return []
        text = self.jsonl.read_text(encoding="utf-8")
        lines = text.split("\n")
        records, torn = [], lines[-1] != ""
        for number, line in enumerate(lines[:-1], start=1):
            try:
                records.append(json.loads(line))
            except json.JSONDecodeError:
                raise StudyError(f"{self.jsonl} line {number} is not a JSON record; remove the folder to start over") from None
        if torn:
            log.warning("dropping the unfinished last line of %s", self.jsonl)
        if torn or not self.csv.exists():
            self._rewrite(records)
        return records

    def _csv_line(self, record: dict[str, Any]) -> str:
        buffer = io.StringIO()
        row = ["" if record.get(c) is None else (repr(record[c]) if isinstance(record[c], float) else record[c]) for c in self.columns]
        csv.writer(buffer, lineterminator="\n").writerow(row)
        return buffer.getvalue()

    def csv_text(self, records: list[dict[str, Any]]) -> str:
        """The CSV text of ``records``: the header line, then one line each."""
        return ",".join(self.columns) + "\n" + "".join(self._csv_line(r) for r in records)

    def _rewrite(self, records: list[dict[str, Any]]) -> None:
        from ..outputs import atomic_write

        atomic_write(self.jsonl, lambda h: h.write("".join(json.dumps(r) + "\n" for r in records)))
        atomic_write(self.csv, lambda h: h.write(self.csv_text(records)))

    def append(self, record: dict[str, Any]) -> None:
        """Append one record to both files, each as a single write, flushed and fsynced."""
        for path, line in ((self.jsonl, json.dumps(record) + "\n"), (self.csv, self._csv_line(record))):
            with open(path, "a", encoding="utf-8") as handle:
                handle.write(line)
                handle.flush()
                os.fsync(handle.fileno())


def _check_folder(out: Path, study: Study, designs: list[dict[str, float]]) -> None:
    marker = out / STUDY_JSON
    content = {"study": str(study.path), "fingerprint": study.fingerprint, "designs": len(designs)}
    if marker.exists():
        try:
            old = json.loads(marker.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            old = {}
        if old.get("fingerprint") != study.fingerprint:
            raise StudyError(
                f"{out} holds the results of another study ({old.get('study', 'unknown')}); "
                "use another --out, or remove the folder to start over"
            )
        return
    write_json(marker, content)


def pareto_front(
    records: list[dict[str, Any]], min_margin: float = 0.0, minimise: str = "peak_tau", maximise: str = "workspace_volume"
) -> list[int]:
    """Ids of the finished designs, with a trajectory margin >= ``min_margin``, that no other such design
    beats on both ``minimise`` and ``maximise``; sorted by ``minimise``."""
    kept = (r for r in records if r["status"] == "ok" and r["margin"] >= min_margin)
    ok = sorted(kept, key=lambda r: (r[minimise], -r[maximise]))
    front, best = [], -np.inf
    for r in ok:
        if r[maximise] > best:
            front.append(r["id"])
            best = r[maximise]
    return front


def sweep_summary(study: Study, records: list[dict[str, Any]]) -> dict[str, Any]:
    """Counts per status, the best design per figure, the Pareto front."""
    ok = [r for r in records if r["status"] == "ok"]
    best = {}
    for metric in ("peak_tau", "peak_tau1", "peak_tau2", "peak_tau3", "energy", "peak_power"):
        if ok:
            r = min(ok, key=lambda r: r[metric])
            best[metric] = {"id": r["id"], "value": r[metric]}
    for metric in ("margin", "workspace_volume", "min_conditioning"):
        if ok:
            r = max(ok, key=lambda r: r[metric])
            best[metric] = {"id": r["id"], "value": r[metric]}
    return {
        "study": str(study.path),
        "method": study.space.method,
        "variables": {n: list(b) for n, b in study.space.bounds.items()},
        "tied": study.space.tied,
        "scale_link_masses": study.space.scale_link_masses,
        "working_mode": study.run.mode.name,
        "designs": len(records),
        "status": {s: sum(r["status"] == s for r in records) for s in STATUSES},
        "best": best,
        "pareto_margin": study.workspace.singular_tolerance,
        "pareto_front": pareto_front(records, study.workspace.singular_tolerance),
        "units": {"peak_tau": "N m", "energy": "J", "peak_power": "W", "workspace_volume": "m^2 rad", "margin": "-"},
    }


def problem_of(study):
    """The evaluator of a study's designs: the closed-form 2-RRC/1-RRS one, or a template's generic one."""
    from ._template_spec import TemplateStudy

    if isinstance(study, TemplateStudy):
        from ._template_design import TemplateProblem

        problem = TemplateProblem(study)
        problem.check()
        return problem
    return DesignProblem.from_study(study)


def template_sweep_summary(study, records: list[dict[str, Any]], columns: tuple[str, ...]) -> dict[str, Any]:
    """A template sweep's counts per status, best design per figure, and Pareto front (peak |tau| vs workspace volume)."""
    from ._template_spec import metric_sense

    ok = [r for r in records if r["status"] == "ok"]
    best = {}
    for metric in (m for m in columns if metric_sense(m)):
        if ok:
            pick = (min if metric_sense(metric) == "min" else max)(ok, key=lambda r: r[metric])
            best[metric] = {"id": pick["id"], "value": pick[metric]}
    tolerance = study.workspace.singular_tolerance
    return {
        "study": str(study.path),
        "template": str(study.template.path),
        "mode": study.mode,
        "method": study.space.method,
        "variables": {n: list(b) for n, b in study.space.bounds.items()},
        "designs": len(records),
        "status": {s: sum(r["status"] == s for r in records) for s in STATUSES},
        "best": best,
        "pareto_margin": tolerance,
        "pareto_front": pareto_front(records, tolerance),
        "units": {"peak_tau": "N m", "energy": "J", "peak_power": "W", "workspace_volume": "m^nx", "margin": "-"},
    }


@dataclasses.dataclass(frozen=True)
class SweepResult:
    """A finished sweep: every record by id, what this run evaluated, and the summary."""

    records: list[dict[str, Any]]
    evaluated: int
    summary: dict[str, Any]


def run_sweep(
    study: Study,
    out: Path,
    executor,
    *,
    progress: bool = True,
    on_record: Callable[[dict[str, Any]], None] | None = None,
) -> SweepResult:
    """Evaluate the study's designs not yet in ``out``, appending each as it arrives, then summarise.

    Args:
        study: a study with a [study] table.
        out: the sweep's folder (created if missing; resumed if it holds this study).
        executor: where tasks run (see _cluster.executor).
        progress: show a progress bar over the tasks.
        on_record: called with each new record once it is saved.

    Raises:
        StudyError: the folder holds another study's results.
        OutputError: a file cannot be written.
    """
    problem = problem_of(study)
    designs = design_points(study.space)
    ensure_directory(out)
    _check_folder(out, study, designs)
    store = ResultStore(out, study.space.names, problem.columns)
    records = {r["id"]: r for r in store.load()}
    todo = [(k, d) for k, d in enumerate(designs) if k not in records]
    if records:
        log.info("resuming: %d of %d designs already done", len(records), len(designs))
    with tqdm(total=len(designs), initial=len(records), desc="designs", unit="design", disable=not progress, leave=False) as bar:
        for _, record in executor.map_unordered(EvaluateTask(problem), todo):
            store.append(record)
            records[record["id"]] = record
            bar.update(1)
            if on_record is not None:
                on_record(record)
    ordered = [records[k] for k in sorted(records)]
    summary = sweep_summary(study, ordered) if problem.columns is None else template_sweep_summary(study, ordered, problem.columns)
    return SweepResult(ordered, len(todo), summary)
