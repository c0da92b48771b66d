"""The graph benchmark's baselines measure what they say (speed itself is the benchmark's job, not a test's)."""

from __future__ import annotations

import os

import pytest

from halfcar_ros.bench import ping_pong as bench_ping_pong

DOMAIN = 212


def test_two_process_ping_pong_reports_round_trips() -> None:
    result = bench_ping_pong.ping_pong("events", True, DOMAIN, pings=50)
    assert 0.0 < result["median_us"] <= result["p99_us"]
    assert result["mean_us"] > 0.0 and result["cpu_us_per_round_trip"] > 0.0
    assert result["sched_policy"] == result["ponger_sched_policy"] == os.SCHED_OTHER


def test_sched_fifo_ping_pong_runs_both_processes_under_sched_fifo_or_says_it_cannot() -> None:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except OSError:
        permitted = False
    else:
        permitted = True
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    result = bench_ping_pong.ping_pong_fifo(50, DOMAIN + 1, pings=50)
    if not permitted:
        assert result is None
        pytest.skip("SCHED_FIFO is not permitted here")
    assert result is not None
    assert 0.0 < result["median_us"] <= result["p99_us"]
    assert result["sched_policy"] == result["ponger_sched_policy"] == os.SCHED_FIFO
