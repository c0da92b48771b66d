"""The whole test session runs on halfcar_ros's DDS profile, as every node process does.

Fast DDS reads its XML profiles once per process, at the first ``rclpy.init``: the tests that
start nodes in this process (the in-process graph, the recorder, observers) would otherwise get
Fast DDS's defaults, e.g. histories capped at 5000 samples (see halfcar_ros/nodes/middleware.py).
Processes the tests start inherit the variable; the nodes would set it themselves anyway.
Also the ``start_nodes`` fixture (node executables as processes, with their logs).
"""

from __future__ import annotations

import os
import subprocess
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

import pytest

from halfcar_ros.graph.netns import unavailable_reason
from halfcar_ros.nodes.middleware import use_halfcar_dds_profile
from halfcar_ros.nodes.scheduling import fifo_permitted

use_halfcar_dds_profile()


@pytest.fixture
def start_nodes(tmp_path: Path) -> Iterator[Callable[[dict[str, list[str]], dict[str, str]], dict[str, Any]]]:
    """``start_nodes({name: command}, env)``: start processes, each writing ``tmp_path/<name>.log``.

    Whatever is still running at the end of the test is killed; the logs are closed.
    """
    started: list[tuple[subprocess.Popen[bytes], IO[bytes]]] = []

    def start(commands: dict[str, list[str]], env: dict[str, str]) -> dict[str, Any]:
        procs: dict[str, Any] = {}
        for name, command in commands.items():
            log = (tmp_path / f"{name}.log").open("wb")
            procs[name] = subprocess.Popen(command, env=env, stdout=log, stderr=subprocess.STDOUT)
            started.append((procs[name], log))
        return procs

    yield start
    for proc, log in started:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        log.close()


@pytest.fixture
def netns() -> None:
    """Skip (one line) where network namespaces cannot be made; fail there if HALFCAR_REQUIRE_NETNS=1."""
    reason = unavailable_reason()
    if reason is None:
        return
    if os.environ.get("HALFCAR_REQUIRE_NETNS") == "1":
        pytest.fail(f"{reason} (HALFCAR_REQUIRE_NETNS=1)")
    pytest.skip(reason)


#: A process that pins itself to one CPU, takes SCHED_FIFO 99, says "ready", reads the CLOCK_MONOTONIC time
#: ``at`` from its stdin, waits until then and holds the CPU for ``seconds``: a machine stall made to order
#: (exit 3: not permitted).  ``at`` is chosen once it is ready, so a slow start cannot make it miss ``at``.
_HOG = """
import os, sys, time
cpu, seconds = int(sys.argv[1]), float(sys.argv[2])
os.sched_setaffinity(0, {cpu})
try:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(99))
except OSError:
    sys.exit(3)
print("ready", flush=True)
at = float(sys.stdin.readline())
while time.perf_counter() < at - 0.002:
    time.sleep(0.001)
while time.perf_counter() < at:
    pass
while time.perf_counter() < at + seconds:
    pass
os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))  # the interpreter's exit is not part of it
"""


@pytest.fixture
def machine_stall() -> Iterator[Callable[[list[int], float, float], float]]:
    """``at = machine_stall(cpus, delay, seconds)``: hold each of ``cpus`` at SCHED_FIFO 99 for ``seconds``
    from perf time ``at``, ``delay`` after every holder is ready (however long their start took).

    Skips the test where SCHED_FIFO is not permitted; the processes are waited for at the end.
    """
    import sys

    if not fifo_permitted():
        pytest.skip("SCHED_FIFO is not permitted here")
    started: list[subprocess.Popen[str]] = []

    def stall(cpus: list[int], delay: float, seconds: float) -> float:
        holders = [
            subprocess.Popen(
                [sys.executable, "-c", _HOG, str(cpu), repr(seconds)],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                text=True,
            )
            for cpu in cpus
        ]
        started.extend(holders)
        for holder in holders:
            assert holder.stdout is not None and holder.stdout.readline().strip() == "ready"
        at = time.perf_counter() + delay
        for holder in holders:
            assert holder.stdin is not None
            holder.stdin.write(f"{at!r}\n")
            holder.stdin.close()
        return at

    yield stall
    for proc in started:
        proc.wait(timeout=30)
