"""CPU hogs: they run while asked and are gone afterwards, also when the command beside them fails."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from halfcar_ros.bench.hogs import Hogs


def test_hogs_run_in_the_block_and_are_stopped_after_it() -> None:
    with Hogs(2) as hogs:
        assert hogs.alive() == 2
        procs = list(hogs.procs)
    assert all(p.poll() is not None for p in procs)


def test_the_command_line_returns_the_commands_exit_code_and_stops_the_hogs() -> None:
    code = "import sys; sys.exit(3)"
    result = subprocess.run(
        [sys.executable, "-m", "halfcar_ros.bench.hogs", "2", "--", sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 3
    assert "[hogs] 2 busy loops" in result.stdout
    pids = [int(p) for p in result.stdout.split("(pids ", 1)[1].split(")", 1)[0].split()]
    assert len(pids) == 2
    for pid in pids:  # gone (a pid reused since then would not be a hog of this command)
        assert (
            not Path(f"/proc/{pid}/cmdline").exists() or b"while True" not in Path(f"/proc/{pid}/cmdline").read_bytes()
        )
