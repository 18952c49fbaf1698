"""Where a run's tasks execute: this process, joblib worker processes, or a Dask cluster.

``executor(options, out, key)`` is the one place the backend is chosen. Every executor
runs a job (a picklable callable that turns a batch of tasks into an iterator of results)
over consecutive batches of the tasks and yields the results as batches finish, in any
order; the results never depend on the executor (the plan fixes every task's output).
A worker process that dies is a RunFailure naming the folder and the fix; so is a Dask
cluster left without any worker for ``no_worker_timeout_s``.
"""

from __future__ import annotations

import asyncio
import math
import re
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, TypeVar

from .errors import ConfigError, RunFailure
from .options import RunOptions

R = TypeVar("R")
#: a job: a batch of tasks (each with a ``name``) -> their results, one by one
Job = Callable[[Sequence[Any]], Iterator[R]]


class Executor(Protocol):
    def map(self, job: Job, tasks: list[Any]) -> Iterator[Any]:
        """Yield the results of `job` over all `tasks` as they finish."""
        ...


def executor(options: RunOptions, out: str, key: str) -> Executor:
    """The executor `options` ask for (ConfigError for a backend that cannot run here).

    Parameters
    ----------
    options : RunOptions
        ``backend``, ``workers``, ``scheduler``, ``connect_timeout_s`` and
        ``no_worker_timeout_s`` are used.
    out : str
        The folder being written (named in a killed worker's message).
    key : str
        Prefix of the Dask futures' keys (the run's config hash, short).
    """
    if options.backend == "dask":
        return DaskCluster(options.scheduler, options.connect_timeout_s, options.workers,
                           out, key, options.no_worker_timeout_s)
    if options.backend != "joblib":
        raise ConfigError(f"unknown backend {options.backend!r}; use joblib or dask")
    if options.workers <= 1:
        return InProcess()
    return JoblibWorkers(options.workers, out)


def batches(tasks: list[Any], workers: int) -> list[list[Any]]:
    """Consecutive runs of tasks, two per worker: each batch loads the body models once, and
    several batches per worker keep the workers evenly loaded.

    Parameters
    ----------
    tasks : list, the tasks in plan order
    workers : int, the worker processes (at least 1 is assumed)
    """
    count = min(len(tasks), 2 * max(1, workers))
    edges = [round(i * len(tasks) / count) for i in range(count + 1)]
    return [tasks[a:b] for a, b in zip(edges[:-1], edges[1:], strict=False) if b > a]


def collect(job: Job, batch: Sequence[Any]) -> list[Any]:
    """A job's results over one batch as a list (what a worker process sends back)."""
    return list(job(batch))


@dataclass(frozen=True)
class InProcess:
    """All tasks as one batch in this process: one result at a time, as each task ends."""

    def map(self, job: Job, tasks: list[Any]) -> Iterator[Any]:
        yield from job(tasks)


@dataclass(frozen=True)
class JoblibWorkers:
    """joblib (loky) worker processes on this machine."""

    workers: int
    out: str

    def map(self, job: Job, tasks: list[Any]) -> Iterator[Any]:
        from joblib import Parallel, delayed
        from joblib.externals.loky.process_executor import TerminatedWorkerError

        parallel = Parallel(n_jobs=self.workers, backend="loky",
                            return_as="generator_unordered")
        try:
            for results in parallel(delayed(collect)(job, batch)
                                    for batch in batches(tasks, self.workers)):
                yield from results
        except TerminatedWorkerError as exc:
            codes = re.search(r"exit codes of the workers are (\{.*?\})", str(exc))
            raise RunFailure(killed_message(self.out, f"exit codes {codes.group(1)}" if codes
                                            else "exit code unknown")) from None


@dataclass(frozen=True)
class DaskCluster:
    """The workers of a Dask cluster (the ``cluster`` extra); `workers` is used only when
    the scheduler reports none. With no worker connected for `no_worker_timeout_s`
    seconds (and no task finishing), the run stops: RunFailure."""

    scheduler: str | None
    connect_timeout_s: float
    workers: int
    out: str
    key: str
    no_worker_timeout_s: float = 600.0

    def __post_init__(self) -> None:
        try:
            import distributed  # noqa: F401
        except ImportError:
            raise ConfigError("--backend dask needs the cluster extra: "
                              "pip install 'mocap-pipeline[cluster]'") from None
        if not self.scheduler:
            raise ConfigError("--backend dask needs --scheduler ADDRESS (e.g. tcp://host:8786)")
        for option, value in (("--connect-timeout", self.connect_timeout_s),
                              ("--no-worker-timeout", self.no_worker_timeout_s)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                    not (math.isfinite(value) and value > 0):
                raise ConfigError(f"{option} {value!r}: expected a finite number of seconds "
                                  "above 0")

    def map(self, job: Job, tasks: list[Any]) -> Iterator[Any]:
        from distributed import Client, KilledWorker

        try:
            client = Client(self.scheduler, timeout=self.connect_timeout_s)
        except (OSError, TimeoutError) as exc:
            raise ConfigError(f"cannot reach the Dask scheduler at {self.scheduler} within "
                              f"{self.connect_timeout_s:g} s ({type(exc).__name__}); check the "
                              "address and that the scheduler runs (--connect-timeout to "
                              "wait longer)") from None
        with client:
            workers = len(client.scheduler_info().get("workers", {})) or self.workers
            futures = [client.submit(collect, job, batch, pure=False,
                                     key=f"{self.key}-{batch[0].name}")
                       for batch in batches(tasks, workers)]
            try:
                yield from self._results(client, futures)
            except KilledWorker as exc:
                raise RunFailure(killed_message(self.out, f"Dask: {exc}")) from None

    def _results(self, client, futures: list) -> Iterator[Any]:
        """The futures' results as they finish; RunFailure once no worker has been
        connected for ``no_worker_timeout_s`` while none finished (the scheduler would
        keep the tasks waiting forever)."""
        from distributed import wait

        pending, seen_s = set(futures), time.monotonic()
        poll_s = min(1.0, self.no_worker_timeout_s / 4)
        while pending:
            try:
                done = wait(list(pending), timeout=poll_s, return_when="FIRST_COMPLETED").done
            except (TimeoutError, asyncio.TimeoutError):  # distinct before Python 3.11
                done = set()
            for fut in done:
                pending.discard(fut)
                yield from fut.result()
            if done or client.nthreads():
                seen_s = time.monotonic()
            elif time.monotonic() - seen_s >= self.no_worker_timeout_s:
                raise RunFailure(no_worker_message(self.scheduler, self.no_worker_timeout_s,
                                                   self.out, len(futures) - len(pending),
                                                   len(futures)))


def no_worker_message(scheduler: str | None, timeout_s: float, out: str, finished: int,
                      total: int) -> str:
    """The one-line error of a Dask run left without any worker."""
    return (f"no Dask worker has been connected to the scheduler at {scheduler} for "
            f"{timeout_s:g} s (--no-worker-timeout); {finished} of {total} batches of tasks "
            f"had finished, their shards are kept in {out}: start workers (dask worker "
            f"{scheduler}) and rerun the same command to resume")


def killed_message(out: str, how: str) -> str:
    """The one-line error of a run whose worker process died."""
    return (f"a worker process was killed while writing {out} ({how}; the out-of-memory "
            "killer, or a kill by hand); the finished shards are kept: rerun the same "
            "command to resume (with fewer --workers if memory is short)")
