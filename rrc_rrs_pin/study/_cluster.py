"""Where evaluations run: a dask.distributed cluster, or in this process.

Every evaluation is one dask task. By default the study starts a
``LocalCluster`` of worker processes on this machine (one thread each: the
evaluations are numpy and Pinocchio code that holds the GIL between calls);
``--scheduler ADDRESS`` connects to a running scheduler instead, which is how
a study scales out to more machines.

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
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from ._spec import StudyError

TASK_RETRIES = 2
"""Re-runs of a task whose evaluation raised (an evaluation records a bad design's error itself)."""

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


@contextlib.contextmanager
def executor(scheduler: str | None = None, workers: int | None = None) -> Iterator[SerialExecutor | DaskExecutor]:
    """The executor of a study: a new LocalCluster, an existing scheduler, or this process.

    Args:
        scheduler: the address of a running dask scheduler, e.g. "tcp://10.0.0.5:8786";
            None starts a LocalCluster.
        workers: worker processes of the LocalCluster (default: one per core);
            0 runs everything in this process. Ignored with ``scheduler``.

    Raises:
        StudyError: when the scheduler does not answer, or ``workers`` is negative.
    """
    if workers is not None and workers < 0:
        raise StudyError(f"--workers must be >= 0, got {workers}")
    if scheduler is None and workers == 0:
        yield SerialExecutor()
        return
    from dask.distributed import Client, LocalCluster

    with contextlib.ExitStack() as stack:
        if scheduler is None:
            try:
                cluster = stack.enter_context(
                    # Loopback only; the HTTP server (health checks, dashboard) on a free port, so
                    # that another cluster on this machine, holding dask's default 8787, is no bother.
                    LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                                 dashboard_address=":0", silence_logs=logging.ERROR)  # fmt: skip
                )
            except RuntimeError as error:  # e.g. a nanny that could not start, or Ctrl-C while starting
                raise StudyError(f"cannot start a LocalCluster of {workers or 'one per core'} workers: {error}") from None
            address = cluster
        else:
            address = scheduler
        try:
            client = stack.enter_context(Client(address, timeout=CONNECT_TIMEOUT))
        except (OSError, TimeoutError, ValueError) as error:
            raise StudyError(f"cannot connect to the dask scheduler {scheduler!r}: {error}") from None
        run = DaskExecutor(client)
        log.info("dask: %d workers at %s", run.workers, client.scheduler.address)
        yield run
