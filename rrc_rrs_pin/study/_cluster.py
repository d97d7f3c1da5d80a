"""Where evaluations run: a dask.distributed cluster, or in this process.

Every evaluation is one task. ``--workers N`` starts a ``LocalCluster`` of
N worker processes on this machine (one thread each: the evaluations are
numpy and Pinocchio code that holds the GIL between calls); ``--scheduler
ADDRESS`` connects to a running scheduler instead, which is how a study
scales out to more machines; ``--workers 0`` runs everything in this process.

By default (:class:`AutoExecutor`) a study starts in this process, times its
first evaluation, and starts the cluster only when the rest of the batch
would take longer than :data:`AUTO_CLUSTER_SECONDS` serially: below that, the
cluster's start-up (worker processes importing Pinocchio and numba) costs more
than its second core returns (see scripts/bench_study.py and the README).

Every server the cluster starts (scheduler, workers, the dashboard's HTTP
server) listens on 127.0.0.1 only.

When a worker dies, the scheduler hands its unfinished tasks to another
worker (dask's ``distributed.scheduler.allowed-failures`` decides how many
deaths a task survives), and a LocalCluster's nanny restarts the worker.
Tasks also carry ``retries``, for exceptions that escape an evaluation. An
evaluation itself catches a bad design's errors and returns them as its
result, so a failing design is recorded and never stops the study.
"""

from __future__ import annotations

import contextlib
import logging
import os
import time
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from ._spec import StudyError

TASK_RETRIES = 2
"""Re-runs of a task whose evaluation raised (an evaluation records a bad design's error itself)."""

AUTO_CLUSTER_SECONDS = 120.0
"""Serial seconds the rest of a batch must exceed before the default executor starts a cluster [s].
The cluster pays off beyond S / (1 - t2 / t1) of serial work (S its start-up, t2 / t1 the time on two
workers over one): 20 s / (1 - 1 / 1.7) = 49 s on a free 2-core machine, and 32.6 s / (1 - 11.8 / 15.9)
= 126 s measured here at a load average of 7.6 (scripts/bench_study.py). 120 s keeps the default from
ever being the slower choice by much, at the price of running a 50-120 s batch serially on a free machine."""

LOOPBACK = "127.0.0.1"
"""Where a LocalCluster's scheduler, workers and dashboard listen: this machine only."""

CONNECT_TIMEOUT = 10.0
"""Seconds to wait for ``--scheduler ADDRESS`` to answer [s]."""

log = logging.getLogger(__name__)


class SerialExecutor:
    """Runs every task in this process, in order: for debugging (``--workers 0``) and reference runs."""

    workers = 0

    def map_unordered(self, fn: Callable[[Any], Any], items: Iterable[Any]) -> Iterator[tuple[int, Any]]:
        """Yield (index, fn(item)) as each finishes."""
        for k, item in enumerate(items):
            yield k, fn(item)

    def map(self, fn: Callable[[Any], Any], items: Iterable[Any]) -> list[Any]:
        """[fn(item) for item in items]: the ``workers`` map of differential_evolution."""
        return [fn(item) for item in items]


class DaskExecutor:
    """Runs tasks on a dask.distributed client.

    Attributes:
        client: the dask client.
    """

    def __init__(self, client):
        self.client = client

    @property
    def workers(self) -> int:
        """How many workers the scheduler has now."""
        return len(self.client.scheduler_info(n_workers=-1)["workers"])

    def map_unordered(self, fn: Callable[[Any], Any], items: Iterable[Any]) -> Iterator[tuple[int, Any]]:
        """Yield (index, fn(item)) in the order the tasks finish; a task that failed past its retries raises."""
        from dask.distributed import as_completed

        items = list(items)
        futures = self.client.map(fn, items, retries=TASK_RETRIES, pure=False)
        index = {f.key: k for k, f in enumerate(futures)}
        try:
            for future in as_completed(futures):
                yield index[future.key], future.result()
        finally:
            # An interrupted study cancels what it has not collected.
            self.client.cancel([f for f in futures if not f.done()])

    def map(self, fn: Callable[[Any], Any], items: Iterable[Any]) -> list[Any]:
        """[fn(item) for item in items] on the cluster, in order."""
        futures = self.client.map(fn, list(items), retries=TASK_RETRIES, pure=False)
        return self.client.gather(futures)


def _local_cluster(stack: contextlib.ExitStack, workers: int | None):
    """A LocalCluster on loopback, entered on ``stack``; its workers ignore Ctrl-C (this process handles it)."""
    from dask.distributed import LocalCluster

    from ..cli._lifecycle import quiet_interrupts

    try:
        with quiet_interrupts():  # the worker processes spawned now inherit an ignored SIGINT
            return stack.enter_context(
                # dashboard_address=":0" would bind every interface; the dashboard and the health checks
                # stay on loopback, on a free port, so that another cluster holding 8787 is no bother.
                LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host=LOOPBACK,
                             dashboard_address=f"{LOOPBACK}:0", silence_logs=logging.CRITICAL)  # fmt: skip
            )
    except RuntimeError as error:  # e.g. a nanny that could not start
        raise StudyError(f"cannot start a LocalCluster of {workers or 'one per core'} workers: {error}") from None


def _client(stack: contextlib.ExitStack, address, scheduler: str | None):
    from dask.distributed import Client

    try:
        return stack.enter_context(Client(address, timeout=CONNECT_TIMEOUT))
    except (OSError, TimeoutError, ValueError) as error:
        raise StudyError(f"cannot connect to the dask scheduler {scheduler!r}: {error}") from None


class AutoExecutor:
    """Runs in this process until a batch's measured cost says the cluster is worth starting.

    Each batch (a ``map_unordered`` or ``map`` call) runs its first two items
    here and times them; when the rest, at the faster of the two, would take
    more than :data:`AUTO_CLUSTER_SECONDS`, a LocalCluster of one worker per core
    starts and takes the rest, and every later batch. On a one-core machine it
    never starts one.

    Args:
        stack: where the cluster, once started, is closed.
        threshold: the serial seconds beyond which the cluster starts [s].
    """

    def __init__(self, stack: contextlib.ExitStack, threshold: float = AUTO_CLUSTER_SECONDS):
        self._stack = stack
        self._threshold = threshold
        self._cluster: DaskExecutor | None = None
        self.started_after: float | None = None  # the estimate [s] that started the cluster, for the log
        self._times: list[float] = []  # seconds of each item timed in this process, this batch

    @property
    def workers(self) -> int:
        return 0 if self._cluster is None else self._cluster.workers

    def _worth_a_cluster(self, seconds_per_item: float, remaining: int) -> bool:
        estimate = seconds_per_item * remaining
        if self._cluster is None and (os.cpu_count() or 1) > 1 and estimate > self._threshold:
            self._cluster = DaskExecutor(_client(self._stack, _local_cluster(self._stack, None), None))
            self.started_after = estimate
            log.info("dask: %.0f s of serial work left; started %d workers", estimate, self._cluster.workers)
        return self._cluster is not None

    def _serial_start(self, fn, items) -> Iterator[tuple[int, Any]]:
        """Run the first :data:`_TIMED_ITEMS` items here, yielding (index, result), and time them."""
        self._times = []
        for k, item in enumerate(items[:_TIMED_ITEMS]):
            start = time.perf_counter()
            result = fn(item)
            self._times.append(time.perf_counter() - start)
            yield k, result

    def _decide(self, items) -> bool:
        # The fastest item timed: the first one pays this process's one-time costs (imports, numba's
        # kernel, caches), which the rest does not, and which would overstate the work left.
        return len(items) > _TIMED_ITEMS and self._worth_a_cluster(min(self._times), len(items) - _TIMED_ITEMS)

    def map_unordered(self, fn: Callable[[Any], Any], items: Iterable[Any]) -> Iterator[tuple[int, Any]]:
        """Yield (index, fn(item)) as each finishes."""
        items = list(items)
        if self._cluster is not None:
            yield from self._cluster.map_unordered(fn, items)
            return
        yield from self._serial_start(fn, items)
        if self._decide(items):
            for k, result in self._cluster.map_unordered(fn, items[_TIMED_ITEMS:]):
                yield k + _TIMED_ITEMS, result
            return
        for k, item in enumerate(items[_TIMED_ITEMS:], start=_TIMED_ITEMS):
            yield k, fn(item)

    def map(self, fn: Callable[[Any], Any], items: Iterable[Any]) -> list[Any]:
        """[fn(item) for item in items]."""
        items = list(items)
        if self._cluster is not None:
            return self._cluster.map(fn, items)
        first = [result for _, result in self._serial_start(fn, items)]
        if self._decide(items):
            return first + list(self._cluster.map(fn, items[_TIMED_ITEMS:]))
        return first + [fn(item) for item in items[_TIMED_ITEMS:]]


_TIMED_ITEMS = 2
"""Items of a batch the default executor runs and times in this process before it decides."""


@contextlib.contextmanager
def executor(scheduler: str | None = None, workers: int | None = None) -> Iterator[SerialExecutor | DaskExecutor | AutoExecutor]:
    """The executor of a study: this process first (the default), a LocalCluster, or an existing scheduler.

    Args:
        scheduler: the address of a running dask scheduler, e.g. "tcp://10.0.0.5:8786".
        workers: None (the default): :class:`AutoExecutor`; N > 0: a LocalCluster
            of N worker processes; 0: this process only. Ignored with ``scheduler``.

    Raises:
        StudyError: when the scheduler does not answer, the cluster cannot
            start, or ``workers`` is negative.
    """
    if workers is not None and workers < 0:
        raise StudyError(f"--workers must be >= 0, got {workers}")
    if scheduler is None and workers == 0:
        yield SerialExecutor()
        return
    with contextlib.ExitStack() as stack:
        if scheduler is None and workers is None:
            yield AutoExecutor(stack)
            return
        address = _local_cluster(stack, workers) if scheduler is None else scheduler
        client = _client(stack, address, scheduler)
        run = DaskExecutor(client)
        log.info("dask: %d workers at %s", run.workers, client.scheduler.address)
        yield run
