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
