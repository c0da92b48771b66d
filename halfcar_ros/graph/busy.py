"""Whether a child process is still working or waits for nothing: the growth of its CPU time.

On a machine that cannot keep up, a node ends its run seconds after the plant: the power monitor
answering the states it has received, the recorder writing what is queued after its SIGINT.  A
fixed grace would then fail the run, or SIGTERM a recorder that is still writing, and lose data
that was already on this machine.  A process whose CPU time (its threads' and its children's)
grew by at least :data:`BUSY_SHARE` of one CPU over the last :data:`WINDOW_S` is working, and its
grace is extended, by at most :data:`EXTENSION_S`.  A process waiting for a message that never
comes uses next to no CPU and gets the plain grace.
"""

from __future__ import annotations

import os
import time
from collections import deque
from pathlib import Path

#: The share of one CPU over the window above which a process is working.
BUSY_SHARE = 0.2
#: The window the share is measured over [s] (a shorter history counts once it is a quarter of it).
WINDOW_S = 1.0
#: How long a working process's grace is extended at most [s].
EXTENSION_S = 120.0


def cpu_seconds(pid: int) -> float | None:
    """User + system CPU time of process ``pid``, its threads and its children alive [s]; None once it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    total = (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime, stime
    try:
        children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    except OSError:
        children = []
    for child in children:
        total += cpu_seconds(int(child)) or 0.0
    return total


class BusyWatch:
    """``sample(pids)`` at every look; ``busy(pid)``: whether that process is still working (see the module)."""

    def __init__(self, share: float = BUSY_SHARE, window_s: float = WINDOW_S) -> None:
        self.share = share
        self.window_s = window_s
        self._samples: dict[int, deque[tuple[float, float]]] = {}

    def sample(self, pids: list[int]) -> None:
        now = time.monotonic()
        for pid in pids:
            cpu = cpu_seconds(pid)
            if cpu is None:
                continue
            samples = self._samples.setdefault(pid, deque())
            samples.append((now, cpu))
            while len(samples) > 2 and now - samples[1][0] >= self.window_s:
                samples.popleft()

    def busy(self, pid: int) -> bool:
        samples = self._samples.get(pid)
        if not samples or len(samples) < 2:
            return False
        (t0, c0), (t1, c1) = samples[0], samples[-1]
        if t1 - t0 < self.window_s / 4:
            return False
        return (c1 - c0) / (t1 - t0) >= self.share


def waited_text(names: list[str], after_s: float, since: str, grace_s: float) -> str:
    """The warning of a wait beyond a grace for processes still working (``since``: what the grace counts from)."""
    return (
        f"{', '.join(names)} ended {after_s:.1f} s after {since}, beyond the {grace_s:g} s grace: still working "
        "through what it had received (the machine did not keep up); run_graph waited for it"
    )
