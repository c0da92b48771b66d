"""Running a sweep's tasks: in this process, on a local Dask cluster, or on an existing one.

* ``workers=0``: every task in this process, in order (no Dask; the reference for the others);
* default: a local Dask cluster (``distributed.LocalCluster``), one single-threaded worker process
  per core, bound to 127.0.0.1, no dashboard;
* ``scheduler="tcp://host:port"``: an existing Dask cluster.

Each finished task's rows go straight to the store (:class:`halfcar_ros.sweep.store.Store`), so
results stream to disk and memory does not grow with the sweep.  Tasks are submitted a window at
a time (a few per worker) rather than all at once, for the same reason.  A worker that dies takes
its running tasks with it; the scheduler reschedules them on the others (Dask's own mechanism),
and since only this process writes parts, nothing half-written reaches the store.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import pandas as pd

from halfcar_ros.sweep.grid import Grid, chunk_count, make_task
from halfcar_ros.sweep.results import run_task
from halfcar_ros.sweep.store import Store

#: tasks in flight per worker (the window)
IN_FLIGHT_PER_WORKER = 4
#: how long to try reaching a ``--scheduler`` before giving up
CONNECT_TIMEOUT = "10s"
#: Dask's nannies start workers with ``MALLOC_TRIM_THRESHOLD_=65536``, so glibc gives every freed
#: numpy array back to the kernel and maps it afresh for the next: a task then takes about 30x the
#: page faults and 1.5x the CPU of the same task in this process (doc/performance.md).  The local
#: cluster's workers keep glibc's own (adaptive) thresholds, as this process has them.
WORKER_ENV_DROPPED = ("MALLOC_TRIM_THRESHOLD_",)


class ProgressBar:
    """``[sweep] [#####.....] 1234/6000 runs  20.6 %  12 s elapsed, ETA 47 s`` on stderr.

    On a terminal one line rewritten in place; otherwise (a log, a pipe) a line per tenth."""

    def __init__(self, total: int, done: int = 0, stream: Any = None) -> None:
        self.total = max(total, 1)
        self.start_done = done
        self.done = done
        self.started = time.monotonic()
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._tenth = -1

    def text(self) -> str:
        elapsed = time.monotonic() - self.started
        fresh = self.done - self.start_done
        rate = fresh / elapsed if elapsed > 0 and fresh > 0 else 0.0
        eta = f"ETA {(self.total - self.done) / rate:.0f} s" if rate > 0 else "ETA --"
        filled = int(30 * self.done / self.total)
        return (
            f"[sweep] [{'#' * filled}{'.' * (30 - filled)}] {self.done}/{self.total} runs "
            f"{100.0 * self.done / self.total:5.1f} %  {elapsed:.0f} s elapsed, {eta}"
        )

    def update(self, done: int) -> None:
        self.done = done
        if self.tty:
            self.stream.write("\r" + self.text() + ("\n" if done >= self.total else ""))
        elif (tenth := 10 * done // self.total) != self._tenth:
            self._tenth = tenth
            self.stream.write(self.text() + "\n")
        self.stream.flush()


@contextmanager
def dask_client(workers: int | None, scheduler: str | None) -> Iterator[Any]:
    """A ``distributed.Client``: to ``scheduler``, or to a new local cluster of ``workers`` processes."""
    import distributed

    dist: Any = distributed  # untyped API
    Client, LocalCluster = dist.Client, dist.LocalCluster
    if scheduler:
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT)
        except (OSError, TimeoutError, ValueError) as exc:
            from halfcar_ros.cli.common import UsageError

            raise UsageError(f"--scheduler {scheduler}: cannot reach a Dask scheduler there ({exc})") from None
        with client:
            yield client
        return
    n = workers if workers else (os.cpu_count() or 1)
    import dask

    dropped = {f"distributed.nanny.pre-spawn-environ.{name}": None for name in WORKER_ENV_DROPPED}
    own_env = dict(os.environ)  # a nanny writes its workers' variables into this process's environment
    try:
        with (
            dask.config.set(dropped),
            LocalCluster(
                n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
            ) as cluster,
            Client(cluster) as client,
        ):
            yield client
    finally:
        for name in set(os.environ) - set(own_env):
            del os.environ[name]
        os.environ.update(own_env)


def tuned_workers(client: Any) -> str | None:
    """One line naming the workers that run with a variable of :data:`WORKER_ENV_DROPPED` set, else None."""

    def env() -> dict[str, str]:
        return {name: os.environ[name] for name in WORKER_ENV_DROPPED if name in os.environ}

    found: dict[str, dict[str, str]] = client.run(env)
    slow = sorted(address for address, values in found.items() if values)
    if not slow:
        return None
    values = sorted({f"{k}={v}" for address in slow for k, v in found[address].items()})
    return (
        f"[sweep] note: {len(slow)} of {len(found)} workers run with {', '.join(values)} (a Dask nanny's default), "
        "which makes each task about 1.5x slower; doc/running.md#sweeps-on-a-dask-cluster"
    )


def run_sweep(
    grid: Grid, store: Store, workers: int | None = None, scheduler: str | None = None, quiet: bool = False
) -> int:
    """Run every unfinished chunk of ``grid`` into ``store``; returns the number of chunks run now."""
    total = chunk_count(grid)
    todo = [c for c in range(total) if c not in store.finished()]
    runs_per_chunk = grid.chunk * len(grid.controllers)
    n_runs = grid.size * len(grid.controllers)
    bar = None if quiet else ProgressBar(n_runs, min(n_runs, (total - len(todo)) * runs_per_chunk))
    done_runs = 0 if bar is None else bar.done

    def finished(chunk: int, rows: pd.DataFrame) -> None:
        nonlocal done_runs
        store.write(chunk, rows)
        done_runs += len(rows)
        if bar is not None:
            bar.update(done_runs)

    if not todo:
        if bar is not None:
            bar.update(n_runs)
        return 0
    if workers == 0 and not scheduler:
        for chunk in todo:
            finished(chunk, run_task(make_task(grid, chunk)))
        return len(todo)
    with dask_client(workers, scheduler) as client:
        if scheduler and (note := tuned_workers(client)):
            print(note, file=sys.stderr, flush=True)
        _run_on_dask(client, grid, todo, finished)
    return len(todo)


def _run_on_dask(client: Any, grid: Grid, todo: list[int], finished: Callable[[int, pd.DataFrame], None]) -> None:
    import distributed

    as_completed: Any = distributed.as_completed  # type: ignore[attr-defined]
    n_workers = max(1, len(client.scheduler_info().get("workers", {})))
    window = IN_FLIGHT_PER_WORKER * n_workers
    pending = iter(todo)
    chunk_of: dict[str, int] = {}

    def submit() -> Any:
        chunk = next(pending, None)
        if chunk is None:
            return None
        future = client.submit(run_task, make_task(grid, chunk), key=f"halfcar-sweep-{grid.digest}-{chunk}")
        chunk_of[future.key] = chunk
        return future

    first = [f for f in (submit() for _ in range(window)) if f is not None]
    queue = as_completed(first, with_results=True)
    for future, rows in queue:
        finished(chunk_of.pop(future.key), rows)
        future.release()
        nxt = submit()
        if nxt is not None:
            queue.add(nxt)
