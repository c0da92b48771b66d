"""Whether a process is still working: real child processes that burn a CPU, sleep, or work through a child."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator

import pytest

from halfcar_ros.graph.busy import BusyWatch, thread_states

SPIN = "while True: pass"


@pytest.fixture
def children() -> Iterator[list[subprocess.Popen[bytes]]]:
    """The processes a test starts, each in a session of its own: killed with everything they started."""
    started: list[subprocess.Popen[bytes]] = []
    yield started
    for popen in started:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(popen.pid, signal.SIGKILL)  # a shell's spinning child too, not only the shell
        popen.wait()


def _watch(pids: list[int], seconds: float = 1.2) -> BusyWatch:
    watch = BusyWatch()
    until = time.monotonic() + seconds
    while time.monotonic() < until:
        watch.sample(pids)
        time.sleep(0.05)
    return watch


def test_a_spinning_process_is_busy_a_sleeping_one_is_not_and_children_count(
    children: list[subprocess.Popen[bytes]],
) -> None:
    spinning = subprocess.Popen([sys.executable, "-c", SPIN], start_new_session=True)
    sleeping = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"], start_new_session=True)
    # the work is the shell's child's (``; true`` keeps the shell from exec-ing it)
    parent = subprocess.Popen(["sh", "-c", f"{sys.executable} -c '{SPIN}'; true"], start_new_session=True)
    children += [spinning, sleeping, parent]
    time.sleep(0.3)  # the sleeping one's start-up (imports) is CPU too
    watch = _watch([spinning.pid, sleeping.pid, parent.pid])
    assert watch.busy(spinning.pid) and watch.busy(parent.pid)
    assert not watch.busy(sleeping.pid)
    assert not watch.busy(12345678)  # never sampled


def test_the_states_of_a_gone_process_are_none_and_a_spinning_one_is_runnable(
    children: list[subprocess.Popen[bytes]],
) -> None:
    done = subprocess.Popen([sys.executable, "-c", "pass"])
    done.wait()
    assert thread_states(done.pid) is None
    spinning = subprocess.Popen([sys.executable, "-c", SPIN], start_new_session=True)
    children.append(spinning)
    seen: set[str] = set()
    for _ in range(40):  # runnable whenever it is looked at, whether or not it has a CPU at that moment
        seen |= thread_states(spinning.pid) or set()
        time.sleep(0.01)
    assert "R" in seen
