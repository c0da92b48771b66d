"""The two-host ping-pong runs across the veth and reports round trips (its speed is the bench's job)."""

from __future__ import annotations

import os

import pytest

from halfcar_ros.bench.two_hosts import two_host_ping_pong
from halfcar_ros.graph.netns import list_namespaces


@pytest.mark.usefixtures("netns")
def test_two_host_ping_pong_reports_round_trips_that_crossed_the_link() -> None:
    result = two_host_ping_pong(pings=50)
    assert 0.0 < result["median_us"] <= result["p99_us"]
    assert result["sched_policy"] == result["ponger_sched_policy"] == os.SCHED_OTHER
    # every ping and every pong (200 of the warm-up, 50 measured) is at least one datagram on the veth
    assert result["udp_packets_rig_to_ecu"] >= 250 and result["udp_packets_ecu_to_rig"] >= 250
    assert not [name for name in list_namespaces() if name.startswith(f"halfcar-{os.getpid()}-")]  # link removed


@pytest.mark.usefixtures("netns")
def test_the_bench_section_reports_the_ratio_and_the_command_age() -> None:
    from halfcar_ros.bench.two_hosts import run_benchmark

    result = run_benchmark(quick=True)
    for key in ("lockstep", "lockstep_composed"):
        lock = result[key]
        [pair_ratio] = lock["ratio_by_run"]
        assert pair_ratio == lock["step_time_us_by_run"][0] / lock["ping_pong_us_by_run"][0] > 0
        assert lock["goal_met"] is (lock["step_over_two_host_ping_pong"] <= 1.5)
    # both forms against the same ping-pong
    assert result["lockstep"]["ping_pong_us_by_run"] == result["lockstep_composed"]["ping_pong_us_by_run"]
    realtime = result["realtime"]
    assert realtime["ticks"] == 3001 and realtime["command_timeout_ms"] == 5.0  # the start tick and 3000 steps
    assert 0 < realtime["command_age_p50_ms"] <= realtime["command_age_p99_ms"]
