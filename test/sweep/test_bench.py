"""The sweep bench's Dask figure on a real local cluster: what it measures adds up (no timing goal here)."""

from __future__ import annotations

import math

from halfcar_ros.sweep.bench import bench_dask


def test_the_dask_figure_splits_the_wall_time_into_the_tasks_and_dask() -> None:
    out = bench_dask(2)
    assert out["runs"] == 48 and out["in_process_s"] > 0 and out["dask_2_workers_s"] > 0
    assert math.isclose(out["parallel_efficiency"], out["in_process_s"] / (2 * out["dask_2_workers_s"]))
    assert math.isclose(out["two_at_once_slowdown"], out["task_time_in_workers_s"] / out["in_process_s"])
    # the tasks' time inside the workers fits in the wall time of two workers
    assert 0 < out["task_time_in_workers_s"] <= 2 * out["dask_2_workers_s"]
    assert 0 <= out["dask_share_of_wall"] < 1 and out["goal_met"] is (out["parallel_efficiency"] >= 0.8)
