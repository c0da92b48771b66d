"""The teardown watchdog: a hung teardown ends with the run's exit code."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from halfcar_ros.nodes.teardown import FAULTHANDLER_TIMEOUT_LINE

CONFIG = str(Path(__file__).resolve().parents[2] / "config" / "halfcar.yaml")


@pytest.mark.parametrize("cancelled", [False, True])
def test_teardown_watchdog_ends_a_hung_teardown_with_the_runs_code(cancelled: bool) -> None:
    """A teardown that hangs past the timeout ends the process with the run's exit code and one line;
    a cancelled watchdog (the teardown finished) does nothing, its backstop included."""
    script = (
        "import time\n"
        "from halfcar_ros.nodes.teardown import TeardownWatchdog\n"
        # hung: a backstop far behind, so that a late watchdog thread (a host's stall) is still first;
        # cancelled: one that would fire during the sleep after
        f"watchdog = TeardownWatchdog(0.3, lambda: 3, 'probe', backstop_s={0.3 if cancelled else 60.0})\n"
        + ("watchdog.cancel()\ntime.sleep(1.2)\nprint('finished')\n" if cancelled else "time.sleep(120)\n")
    )
    result = _run_script(script)
    if cancelled:
        assert (result.returncode, result.stdout.strip(), result.stderr) == (0, "finished", ""), result.stderr
    else:
        assert result.returncode == 3, result.stderr
        assert result.stderr.strip().splitlines() == ["probe: teardown did not finish within 0.3 s; exiting (code 3)"]


def test_teardown_watchdog_backstop_ends_a_hang_that_holds_the_gil() -> None:
    """A C call that hangs holding the GIL (here: libc sleep through ctypes.PyDLL) stops the Python
    watchdog thread too; faulthandler's backstop still ends the process (code 1) with the stack."""
    from halfcar_ros.graph.processes import hung_in_teardown

    script = (
        "import ctypes\n"
        "from halfcar_ros.nodes.teardown import TeardownWatchdog\n"
        "print('[INFO] [0.0] [probe]: summary: steps 1', flush=True)\n"
        "watchdog = TeardownWatchdog(0.3, lambda: 0, 'probe', backstop_s=0.5)\n"
        "ctypes.PyDLL(None).sleep(30)  # holds the GIL for 30 s\n"
    )
    result = _run_script(script)
    assert result.returncode == 1, result.stderr
    assert result.stderr.startswith("Timeout (0:00:00.8"), result.stderr  # faulthandler: 0.3 + 0.5 s
    assert FAULTHANDLER_TIMEOUT_LINE.match(result.stderr.splitlines()[0])
    assert 'File "<string>", line 5 in <module>' in result.stderr  # where it hung
    assert "teardown did not finish" not in result.stderr  # the Python thread never got the GIL
    assert hung_in_teardown(result.stdout + result.stderr)


def _run_script(script: str) -> subprocess.CompletedProcess[str]:
    """Run ``script`` in a fresh interpreter at the repository root (at most 60 s: a hang it does not end fails)."""
    root = Path(__file__).resolve().parents[2]
    return subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=60, cwd=root, env=dict(os.environ)
    )
