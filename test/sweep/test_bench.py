"""The sweep bench's Dask figure on a real local cluster: what it measures adds up (no timing goal here)."""

from __future__ import annotations

import math

from halfcar_ros.sweep.bench import bench_dask


def test_the_dask_figure_splits_the_wall_time_into_the_tasks_and_dask() -> None:
    out = bench_dask(2, rounds=3)
    assert out["runs"] == 48 and out["in_process_s"] > 0 and out["dask_2_workers_s"] > 0
    serial, parallel = out["in_process_s_by_round"], out["dask_2_workers_s_by_round"]
    by_round = [s / (2 * p) for s, p in zip(serial, parallel, strict=True)]
    assert len(by_round) == 3 and out["efficiency_by_round"] == by_round
    assert out["parallel_efficiency"] == sorted(by_round)[1]
    assert math.isclose(out["in_process_s"], sum(out["in_process_s_by_round"]))
    assert math.isclose(out["two_at_once_slowdown"], out["task_time_in_workers_s"] / out["in_process_s"])
    # the tasks' time inside the workers fits in the wall time of two workers
    assert 0 < out["task_time_in_workers_s"] <= 2 * out["dask_2_workers_s"]
    assert 0 <= out["dask_share_of_wall"] < 1 and out["goal_met"] is (out["parallel_efficiency"] >= 0.8)
    assert out["page_faults_per_task_in_process"] >= 0 and out["page_faults_per_task_in_workers"] >= 0
