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

from halfcar_ros.graph import stall_probe


def _probe_record(gaps: list[list[float]], cpu: int = 0, start: float = 0.0, end: float = 10.0) -> dict[str, Any]:
    return {"cpu": cpu, "scheduling": "SCHED_FIFO 99", "sleep_s": 0.0005, "perf_from": start, "perf_to": end,
            "gap_count": len(gaps), "gaps": gaps}  # fmt: skip


def _window(start: float, end: float, misses: int) -> dict[str, Any]:
    return {"tick": 0, "misses": misses, "perf_from": start, "perf_to": end}


def test_attribute_counts_the_episodes_that_overlap_a_gap_of_any_cpu() -> None:
    probes = [_probe_record([[2.0, 2.004]], cpu=0), _probe_record([[5.0, 5.0105], [8.0, 8.001], [5.01, 5.02]], cpu=1)]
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
    # the union of the gap windows (5.0-5.0105 and 5.01-5.02 overlap) over the probes' 10 s
    assert out["probe_gap_coverage"] == pytest.approx((0.004 + 0.020 + 0.001) / 10.0)
    by_cpu = {p["cpu"]: p for p in out["probes"]}
    assert by_cpu[1]["gaps"] == 3
    assert by_cpu[1]["gap_max_ms"] == pytest.approx(10.0)  # 10.5 ms window less the 0.5 ms sleep
    # only the loop's own time counts for the coverage
    clipped = stall_probe.attribute(windows, probes, within=(4.0, 6.0))
    assert clipped["probe_gap_coverage"] == pytest.approx(0.020 / 2.0)
    assert clipped["misses_in_machine_stalls"] == 12


def test_attribute_without_misses_without_probes_and_with_a_probe_not_at_sched_fifo() -> None:
    out = stall_probe.attribute([], [_probe_record([])])
    assert out["episodes"] == 0 and out["misses_outside_machine_stalls"] == 0 and out["probe_gap_coverage"] == 0.0
    windows = [_window(2.0, 2.001, 1)]
    none = stall_probe.attribute(windows, [])
    assert none["misses"] == 1 and none["misses_in_machine_stalls"] is None and none["probe_gap_coverage"] is None
    normal = {**_probe_record([[1.9, 2.1]]), "scheduling": "normal (SCHED_FIFO 99 not permitted: ...)"}
    weak = stall_probe.attribute(windows, [_probe_record([]), normal])
    assert weak["misses_in_machine_stalls"] is None and weak["misses_outside_machine_stalls"] is None
    assert json.loads(json.dumps(weak, allow_nan=False)) == weak  # valid JSON: no NaN anywhere


@pytest.mark.parametrize(
    ("record", "problem"),
    [
        ([], "not a JSON object"),
        (None, "not a JSON object"),
        ({"gaps": [[1, 2]]}, "'perf_from' is not a finite number"),
        ({"perf_from": 0.0, "perf_to": float("inf"), "gaps": []}, "'perf_to' is not a finite number"),
        ({"perf_from": 0.0, "perf_to": 1.0, "gaps": [[1]]}, "'gaps' is not a list of [from, to] pairs of numbers"),
        ({"perf_from": 0.0, "perf_to": 1.0, "gaps": [[1, "x"]]}, "'gaps' is not a list of [from, to] pairs of numbers"),
        ({"perf_from": 0.0, "perf_to": 1.0, "gaps": [[0.1, 0.2]]}, None),
    ],
)
def test_record_problem_names_what_is_wrong(record: object, problem: str | None) -> None:
    assert stall_probe.record_problem(record) == problem


def test_probe_sees_a_cpu_held_at_sched_fifo_99_as_one_gap_covering_the_hold(
    machine_stall: Callable[[list[int], float, float], float],
) -> None:
    """A normal-priority probe on CPU 0 while a SCHED_FIFO 99 process holds CPU 0 for 40 ms."""
    cpu = min(os.sched_getaffinity(0))
    at = machine_stall([cpu], 0.4, 0.040)
    affinity = os.sched_getaffinity(0)
    try:
        record = stall_probe.probe(cpu, duration_s=1.0, priority=0)  # pins this (the test) process
    finally:
        os.sched_setaffinity(0, affinity)
    assert record["scheduling"] == "normal" and record["wakeups"] > 10
    # the probe's sleep began before the hold (it could not run during it) and it woke after it
    covering = [(a, b) for a, b in record["gaps"] if a <= at + 0.0005 and b >= at + 0.0395]
    assert len(covering) == 1, record["gaps"]
    a, b = covering[0]
    # at normal priority the probe wakes after the hold once the scheduler gives it the CPU (beside
    # make test-loaded's hogs 10 ms more, 50.3 ms); the hold itself is 40 ms
    assert b - a >= 0.0395


def test_probe_cli_writes_its_record_when_stopped_and_rejects_a_cpu_it_may_not_use(tmp_path: Path) -> None:
    out = tmp_path / "probe.json"
    cpu = min(os.sched_getaffinity(0))
    proc = subprocess.Popen(
        [sys.executable, "-m", "halfcar_ros.graph.stall_probe", "--cpu", str(cpu), "--out", str(out)],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None and proc.stdout.readline().strip() == stall_probe.READY_LINE
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=10) == 0
    record = json.loads(out.read_text())
    assert record["cpu"] == cpu and record["wakeups"] > 10
    assert record["perf_to"] - record["perf_from"] >= 0.5
    assert [p.name for p in tmp_path.iterdir()] == ["probe.json"]  # no partial file left
    bad = subprocess.run(
        [sys.executable, "-m", "halfcar_ros.graph.stall_probe", "--cpu", "999", "--out", str(tmp_path / "x.json")],
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2
    assert "--cpu 999: allowed: one of" in bad.stderr
    assert not (tmp_path / "x.json").exists()
