"""SCHED_FIFO taken for the run and dropped for the teardown; the realtime rig's CPU pinning."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from halfcar_ros.nodes.scheduling import auto_cpus

CONFIG = str(Path(__file__).resolve().parents[2] / "config" / "halfcar.yaml")


def test_drop_realtime_priority_puts_every_thread_back_to_normal_scheduling() -> None:
    """The threads created under SCHED_FIFO (as the DDS threads are) all return to SCHED_OTHER."""
    script = (
        "import os, threading\n"
        "from halfcar_ros.nodes.scheduling import drop_realtime_priority\n"
        "try:\n"
        "    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))\n"
        "except OSError:\n"
        "    print('not permitted'); raise SystemExit(0)\n"
        "gate = threading.Event()\n"
        "workers = [threading.Thread(target=gate.wait) for _ in range(3)]\n"
        "for w in workers: w.start()\n"
        "tids = [int(t) for t in os.listdir('/proc/self/task')]\n"
        "before = sum(os.sched_getscheduler(t) == os.SCHED_FIFO for t in tids)\n"
        "changed = drop_realtime_priority()\n"
        "after = sum(os.sched_getscheduler(t) == os.SCHED_FIFO for t in tids)\n"
        "gate.set()\n"
        "print(before, changed, after)\n"
    )
    result, _wall = _run_script(script)
    assert result.returncode == 0, result.stderr
    if result.stdout.strip() == "not permitted":
        pytest.skip("SCHED_FIFO is not permitted here")
    assert result.stdout.split() == ["4", "4", "0"], result.stdout


@pytest.mark.parametrize(
    ("nodes", "mode", "allowed", "expected"),
    [
        (["plant_simulator"], "realtime", {0, 1}, {1}),
        (["road_profile"], "realtime", {0, 1}, {1}),
        (["controller"], "realtime", {0, 1}, {0}),
        (["recorder"], "realtime", {1, 0}, {0}),
        (["power_monitor"], "realtime", {2, 5, 7, 3}, {5}),
        (["plant_simulator"], "realtime", {2, 5, 7, 3}, {7}),
        (["road_profile", "plant_simulator", "controller", "power_monitor"], "realtime", {0, 1}, {1}),  # composed
        (["plant_simulator"], "lockstep", {0, 1}, None),
        (["controller"], "realtime", {3}, None),  # one CPU: nothing to split
        (["bag_player"], "realtime", {0, 1}, None),  # not part of the rig
    ],
)
def test_auto_pins_the_plants_side_to_the_last_cpu_and_the_rest_to_the_one_before(
    nodes: list[str], mode: str, allowed: set[int], expected: set[int] | None
) -> None:
    assert auto_cpus(nodes, mode, allowed) == expected


def test_the_dds_threads_inherit_the_cpu_the_process_took_before_rclpy_init() -> None:
    """What the nodes rely on: pinned before ``rclpy.init``, every thread Fast DDS starts there runs
    on that CPU (the receive and event threads do the work of every message)."""
    script = (
        "import os, rclpy\n"
        "from halfcar_ros.nodes.scheduling import take_cpus\n"
        "cpu = max(os.sched_getaffinity(0))\n"
        "note = take_cpus({cpu})\n"
        "context = rclpy.Context()\n"
        "rclpy.init(context=context, domain_id=48)\n"
        "node = rclpy.create_node('pinned', context=context)\n"
        "tids = [int(t) for t in os.listdir('/proc/self/task')]\n"
        "print(note, cpu, len(tids), sorted({c for t in tids for c in os.sched_getaffinity(t)}), sep='|')\n"
        "node.destroy_node(); rclpy.shutdown(context=context)\n"
    )
    result, _wall = _run_script(script)
    assert result.returncode == 0, result.stderr
    note, cpu, threads, used = result.stdout.strip().split("|")
    assert note == f"CPU {cpu}" and int(threads) > 2  # the interpreter's and Fast DDS's
    assert used == f"[{cpu}]", result.stdout


def _run_script(script: str) -> tuple[subprocess.CompletedProcess[str], float]:
    """Run ``script`` in a fresh interpreter at the repository root; the result and its wall time [s]."""
    root = Path(__file__).resolve().parents[2]
    started = time.monotonic()
    result = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=60, cwd=root, env=dict(os.environ)
    )
    return result, time.monotonic() - started
