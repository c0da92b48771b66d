"""SCHED_FIFO taken for the run and dropped for the teardown."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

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


def _run_script(script: str) -> tuple[subprocess.CompletedProcess[str], float]:
    """Run ``script`` in a fresh interpreter at the repository root; the result and its wall time [s]."""
    root = Path(__file__).resolve().parents[2]
    started = time.monotonic()
    result = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=60, cwd=root, env=dict(os.environ)
    )
    return result, time.monotonic() - started
