"""Stopping the run's processes in stages: a process still working after its SIGINT is waited for, one that
ignores it gets SIGTERM after the grace."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import pytest

from halfcar_ros.graph.processes import Proc, stop

#: On SIGINT: work (a busy CPU) for 5 s, then exit 0; as a recorder writes what it has queued.
WORKS_ON = """
import signal, sys, time
def finish(*_):
    until = time.monotonic() + 5.0
    while time.monotonic() < until:
        pass
    sys.exit(0)
signal.signal(signal.SIGINT, finish)
print("ready", flush=True)
time.sleep(60)
"""
#: Ignores SIGINT and waits.
IGNORES = """
import signal, time
signal.signal(signal.SIGINT, signal.SIG_IGN)
print("ready", flush=True)
time.sleep(60)
"""


def _proc(tmp_path: Path, name: str, script: str) -> Proc:
    popen = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE)
    assert popen.stdout is not None and popen.stdout.readline() == b"ready\n"  # its handler is in place
    log_path = tmp_path / f"{name}.log"
    return Proc(name, popen, log_path, log_path.open("wb"))


@pytest.mark.parametrize(("script", "returncode", "waited"), [(WORKS_ON, 0, True), (IGNORES, -signal.SIGTERM, False)])
def test_a_process_still_working_after_its_sigint_is_waited_for_one_that_waits_gets_sigterm(
    tmp_path: Path, script: str, returncode: int, waited: bool
) -> None:
    proc = _proc(tmp_path, "recorder", script)
    notices: list[str] = []
    try:
        # a 2 s grace: the busy watch's looks (every 50 ms) outlast a host's stall
        stop([proc], grace_int=2.0, grace_term=5.0, notices=notices)
    finally:
        proc.log.close()
    assert proc.popen.returncode == returncode  # working: it finished by itself, not by SIGTERM
    if waited:
        assert len(notices) == 1 and notices[0].startswith("recorder ended "), notices
        assert "s after its SIGINT, beyond the 2 s grace: still working" in notices[0]
    else:
        assert notices == []
