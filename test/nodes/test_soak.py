"""Soak (short version): 20 s realtime at 1 kHz with recording: no message lost, memory flat.

The long version is ``python -m halfcar_ros.nodes.soak --duration 600 --out DIR``.
"""

from __future__ import annotations

from pathlib import Path

from halfcar_ros.nodes.soak import MEMORY_GROWTH_MAX, soak


def test_short_soak_loses_nothing_and_memory_stays_flat(tmp_path: Path) -> None:
    report = soak(20.0, tmp_path / "soak", domain_id=86, sample_s=1.0, warmup_s=5.0)
    assert report["run_graph_exit_code"] == 0, report.get("error")
    for topic in ("/halfcar/state", "/halfcar/road", "/halfcar/command", "/halfcar/controller_state", "/halfcar/power"):
        assert report["topics"][topic]["published"] > 0, topic
        assert report["topics"][topic]["lost"] == 0, (topic, report["topics"][topic])
    assert set(report["memory"]) >= {"plant_simulator", "controller", "road_profile", "power_monitor", "recorder"}
    assert report["memory_growth_max"] < MEMORY_GROWTH_MAX, report["memory"]
    assert report["deadline_misses"] is not None
