"""A run's machine stalls set against the plant's deadline misses: the arithmetic and the malformed cases."""

from __future__ import annotations

import json
from pathlib import Path

import pytest


def test_machine_stalls_without_a_plant_summary_or_with_bad_probe_files(tmp_path: Path) -> None:
    from halfcar_ros.graph.machine_stalls import machine_stalls, stall_text

    good = tmp_path / "stall_probe.cpu0.json"
    good.write_text(json.dumps({"cpu": 0, "scheduling": "SCHED_FIFO 99", "sleep_s": 0.0005, "perf_from": 0.0,
                                "perf_to": 10.0, "gap_count": 1, "gaps": [[2.0, 2.005]]}))  # fmt: skip
    bad = tmp_path / "stall_probe.cpu1.json"
    bad.write_text("[]")
    missing = tmp_path / "stall_probe.cpu2.json"
    warnings: list[str] = []
    killed = machine_stalls({"exit_code": -9, "killed": True}, [good, bad, missing], warnings)
    assert killed["plant_summary"] is False and killed["misses"] is None
    assert killed["misses_in_machine_stalls"] is None and len(killed["probes"]) == 1
    assert stall_text(killed) == (
        "stall probe: 1 machine stall seen on 1 CPU (longest 4.5 ms); no plant summary, so no deadline misses to "
        "set against them"
    )
    assert warnings == [
        "stall probe: stall_probe.cpu1.json left out: not a JSON object",
        "stall probe: stall_probe.cpu2.json unreadable (FileNotFoundError); see stall_probe.cpu2.log",
    ]
    plant = {"ticks": 1000.0, "deadline_misses": 4, "deadline_miss_fraction": 0.004, "deadline_miss_episodes": 2,
             "loop_perf_from": 1.0, "loop_perf_to": 3.0,
             "deadline_miss_windows": [{"tick": 1000, "misses": 3, "perf_from": 2.001, "perf_to": 2.006},
                                       {"tick": 1500, "misses": 1, "perf_from": 2.5, "perf_to": 2.501}]}  # fmt: skip
    ran = machine_stalls(plant, [good], [])
    assert ran["misses_in_machine_stalls"] == 3 and ran["deadline_miss_fraction_outside_machine_stalls"] == 0.001
    assert ran["probe_gap_coverage"] == pytest.approx(0.005 / 2.0)
    assert stall_text(ran) == (
        "stall probe: 1 machine stall seen on 1 CPU (longest 4.5 ms); plant deadline misses 4 in 2 episodes, 3 of "
        "them (1 episode) during a machine stall; outside machine stalls 0.100 % of ticks"
    )
    json.dumps(ran, allow_nan=False)
