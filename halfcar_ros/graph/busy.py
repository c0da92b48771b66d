"""Whether a child process is still working or waits for nothing: how often one of its threads is runnable.

On a machine that cannot keep up, a node ends its run seconds after the plant: the power monitor
answering the states it has received, the recorder writing what is queued after its SIGINT.  A
fixed grace would then fail the run, or SIGTERM a recorder that is still writing, and lose data
that was already on this machine.  A process one of whose threads (or its children's) was running
or waiting for a CPU (``R``, or ``D``: in the disk) in at least :data:`BUSY_SHARE` of the looks
over the last :data:`WINDOW_S` is working, and its grace is extended, by at most
:data:`EXTENSION_S`.  Runnable, not CPU time: on a saturated machine a working process gets little
CPU but stays runnable.  A process waiting for a message that never comes sleeps (``S``) between
short wake-ups and gets the plain grace.
"""

from __future__ import annotations

import time
from collections import deque
from pathlib import Path

#: The share of the looks in which a working process has a runnable thread.
BUSY_SHARE = 0.5
#: The window the share is measured over [s] (a shorter history counts once it has MIN_LOOKS looks).
WINDOW_S = 1.0
MIN_LOOKS = 5
#: How long a working process's grace is extended at most [s].
EXTENSION_S = 120.0
#: Thread states that mean working: running or runnable, in uninterruptible (disk) sleep.
WORKING_STATES = frozenset("RD")


def thread_states(pid: int) -> set[str] | None:
    """The states (``/proc``'s one-letter codes) of ``pid``'s threads and its children's; None once it is gone."""
    try:
        tasks = list(Path(f"/proc/{pid}/task").iterdir())
    except OSError:
        return None
    states: set[str] = set()
    for task in tasks:
        try:
            states.add(Path(task, "stat").read_text().rsplit(")", 1)[1].split()[0])
            children = Path(task, "children").read_text().split()
        except (OSError, IndexError):
            continue
        for child in children:
            states |= thread_states(int(child)) or set()
    return states


class BusyWatch:
    """``sample(pids)`` at every look; ``busy(pid)``: whether that process is still working (see the module)."""

    def __init__(self, share: float = BUSY_SHARE, window_s: float = WINDOW_S) -> None:
        self.share = share
        self.window_s = window_s
        self._looks: dict[int, deque[tuple[float, bool]]] = {}

    def sample(self, pids: list[int]) -> None:
        now = time.monotonic()
        for pid in pids:
            states = thread_states(pid)
            if states is None:
                continue
            looks = self._looks.setdefault(pid, deque())
            looks.append((now, bool(states & WORKING_STATES)))
            while looks and now - looks[0][0] > self.window_s:
                looks.popleft()

    def busy(self, pid: int) -> bool:
        looks = self._looks.get(pid)
        if not looks or len(looks) < MIN_LOOKS:
            return False
        return sum(working for _, working in looks) >= self.share * len(looks)


def waited_text(names: list[str], after_s: float, since: str, grace_s: float) -> str:
    """The warning of a wait beyond a grace for processes still working (``since``: what the grace counts from)."""
    return (
        f"{', '.join(names)} ended {after_s:.1f} s after {since}, beyond the {grace_s:g} s grace: still working "
        "through what it had received (the machine did not keep up); run_graph waited for it"
    )
