"""stall_probe: its gaps are real stalls of a CPU, and misses are attributed to the gaps they overlap."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from halfcar_ros import stall_probe


def _probe_record(gaps: list[list[float]], cpu: int = 0, start: float = 0.0, end: float = 10.0) -> dict[str, Any]:
    return {"cpu": cpu, "scheduling": "SCHED_FIFO 99", "sleep_s": 0.0005, "perf_from": start, "perf_to": end,
            "gap_count": len(gaps), "gaps": gaps}  # fmt: skip


def _window(start: float, end: float, misses: int) -> dict[str, Any]:
    return {"tick": 0, "misses": misses, "perf_from": start, "perf_to": end}


def test_attribute_counts_the_episodes_that_overlap_a_gap_of_any_cpu() -> None:
    probes = [_probe_record([[2.0, 2.004]], cpu=0), _probe_record([[5.0, 5.0105], [8.0, 8.001]], cpu=1)]
    windows = [
        _window(2.003, 2.006, 3),  # overlaps cpu0's gap at its end
        _window(4.990, 5.001, 9),  # overlaps cpu1's gap at its start
        _window(6.0, 6.002, 2),  # no gap near
        _window(8.0011, 8.003, 1),  # just after a gap: not explained
    ]
    out = stall_probe.attribute(windows, probes)
    assert out["episodes"] == 4 and out["misses"] == 15
    assert out["episodes_in_machine_stalls"] == 2 and out["misses_in_machine_stalls"] == 12
    assert out["misses_outside_machine_stalls"] == 3
    assert out["probe_gap_coverage"] == pytest.approx((0.004 + 0.0105 + 0.001) / 20.0)
    by_cpu = {p["cpu"]: p for p in out["probes"]}
    assert by_cpu[1]["gaps"] == 2
    assert by_cpu[1]["gap_max_ms"] == pytest.approx(10.0)  # 10.5 ms window less the 0.5 ms sleep
    assert by_cpu[1]["held_off_ms"] == pytest.approx(10.0 + 0.5)


def test_attribute_without_misses_or_gaps() -> None:
    out = stall_probe.attribute([], [_probe_record([])])
    assert out["episodes"] == 0 and out["misses_outside_machine_stalls"] == 0 and out["probe_gap_coverage"] == 0.0


def test_probe_sees_a_cpu_held_at_sched_fifo_99_as_one_gap_covering_the_hold(
    machine_stall: Callable[[list[int], float, float], list[subprocess.Popen[bytes]]],
) -> None:
    """A normal-priority probe on CPU 0 while a SCHED_FIFO 99 process holds CPU 0 for 40 ms."""
    cpu = min(os.sched_getaffinity(0))
    at = time.perf_counter() + 0.4
    machine_stall([cpu], at, 0.040)
    affinity = os.sched_getaffinity(0)
    try:
        record = stall_probe.probe(cpu, duration_s=1.0, priority=0)  # pins this (the test) process
    finally:
        os.sched_setaffinity(0, affinity)
    assert record["scheduling"] == "normal" and record["wakeups"] > 500
    covering = [(a, b) for a, b in record["gaps"] if a <= at + 0.001 and b >= at + 0.039]
    assert len(covering) == 1, record["gaps"]
    a, b = covering[0]
    assert 0.040 <= b - a < 0.060


def test_probe_cli_writes_its_record_when_stopped_and_rejects_a_cpu_it_may_not_use(tmp_path: Path) -> None:
    out = tmp_path / "probe.json"
    proc = subprocess.Popen([sys.executable, "-m", "halfcar_ros.stall_probe", "--cpu", "0", "--out", str(out)])
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=10) == 0
    record = json.loads(out.read_text())
    assert record["cpu"] == 0 and record["wakeups"] > 200
    assert record["perf_to"] - record["perf_from"] >= 0.5
    assert [p.name for p in tmp_path.iterdir()] == ["probe.json"]  # no partial file left
    bad = subprocess.run(
        [sys.executable, "-m", "halfcar_ros.stall_probe", "--cpu", "999", "--out", str(tmp_path / "x.json")],
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2
    assert "--cpu 999: allowed: one of" in bad.stderr
    assert not (tmp_path / "x.json").exists()
