"""The sweep's local Dask cluster on real worker processes: its workers run without the nanny's
``MALLOC_TRIM_THRESHOLD_``, so a task page-faults as little as in this process; this process's own
environment is left as it was; and workers that do run with it are named in one line."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

from halfcar_ros.sweep.bench import _grid_file, timed_task
from halfcar_ros.sweep.execute import WORKER_ENV_DROPPED, dask_client, tuned_workers
from halfcar_ros.sweep.grid import load_grid, make_task


def _task(tmp: Path) -> object:
    grid = load_grid(_grid_file(tmp, 8, 2.0, "conventional, composite", 8))
    return make_task(grid, 0)


def _faults_per_task(client: Any, task: object) -> float:
    run = client.submit
    for _ in range(2):  # warm: numba loaded, glibc's thresholds grown
        run(timed_task, task, pure=False).result()
    counts = [run(timed_task, task, pure=False).result()[2] for _ in range(5)]
    return sorted(counts)[2]


def test_the_local_cluster_drops_the_trim_threshold_and_leaves_this_process_as_it_was() -> None:
    def worker_env() -> dict[str, str | None]:  # nested: sent to the workers by value
        return {name: os.environ.get(name) for name in (*WORKER_ENV_DROPPED, "OMP_NUM_THREADS")}

    before = dict(os.environ)
    with dask_client(2, None) as client:
        seen = client.run(worker_env)
        assert len(seen) == 2
        for env in seen.values():
            assert env["MALLOC_TRIM_THRESHOLD_"] is None
            assert env["OMP_NUM_THREADS"] == "1"  # Dask's other worker settings stay
        assert tuned_workers(client) is None
    assert dict(os.environ) == before


def test_workers_with_the_nanny_default_are_named_and_fault_far_more_per_task() -> None:
    import distributed

    with tempfile.TemporaryDirectory() as tmp:
        task = _task(Path(tmp))
        before = dict(os.environ)
        try:
            with (
                distributed.LocalCluster(
                    n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
                ) as cluster,
                distributed.Client(cluster) as client,
            ):
                note = tuned_workers(client)
                default_faults = _faults_per_task(client, task)
        finally:
            os.environ.clear()
            os.environ.update(before)
        assert note is not None and "1 of 1 workers run with MALLOC_TRIM_THRESHOLD_=65536" in note
        with dask_client(1, None) as client:
            own_faults = _faults_per_task(client, task)
    print(f"page faults per task: {own_faults:.0f} on the sweep's cluster, {default_faults:.0f} with the default")
    # measured 106 against 9726 and 1797 against 5691 (tasks of 8 scenarios x 2 controllers x 2 s)
    assert 2 * own_faults < default_faults
