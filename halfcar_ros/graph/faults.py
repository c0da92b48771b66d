"""Injected faults of a run (``--kill NODE@T``, ``--restart NODE@T``), timed from the plant's start of stepping."""

from __future__ import annotations

import contextlib
import signal
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from halfcar_ros.cli.common import UsageError
from halfcar_ros.graph.processes import Proc


@dataclass(frozen=True)
class Fault:
    """``action`` ('kill' = SIGKILL, 'restart') of ``node`` at ``at_s`` after the plant started."""

    action: str
    node: str
    at_s: float


def parse_fault(action: str, text: str, allowed: Sequence[str]) -> Fault:
    """``NODE@SECONDS`` -> :class:`Fault` with NODE one of ``allowed``; UsageError naming what is allowed."""
    name, sep, at = text.partition("@")
    if not sep or name not in allowed:
        raise UsageError(f"--{action} {text}: allowed: NODE@SECONDS with NODE one of {', '.join(allowed)}")
    try:
        seconds = float(at)
    except ValueError:
        seconds = float("nan")
    if not 0.0 <= seconds < float("inf"):
        raise UsageError(f"--{action} {text}: SECONDS must be a finite number >= 0")
    return Fault(action, name, seconds)


#: ``relaunch(node, command, log_name)``: start a node again, as the run started it.
Relaunch = Callable[[str, list[str], str], Proc]
#: Further faults on the same clock (e.g. the link's, graph/link_schedule.py): called with the seconds
#: since the plant started.
Timed = Callable[[float], None]


class FaultInjector:
    """Carries out the faults once the plant has started stepping (:meth:`plant_started`)."""

    def __init__(self, faults: Sequence[Fault], procs: list[Proc], relaunch: Relaunch) -> None:
        self.pending = sorted(faults, key=lambda f: f.at_s)
        self.procs = procs
        self.relaunch = relaunch
        self.origin: float | None = None
        #: what was done: action, node, at_s, planned_s, wall_time, pid or note
        self.done: list[dict[str, Any]] = []
        self.restarts: dict[str, int] = {}
        self.timed: list[Timed] = []

    def plant_started(self) -> None:
        if self.origin is None:
            self.origin = time.monotonic()

    def poll(self, graph: list[Proc]) -> None:
        """Carry out the faults that are due; a restarted process is appended to ``graph``."""
        if self.origin is None:
            return
        elapsed = time.monotonic() - self.origin
        for timed in self.timed:
            timed(elapsed)
        while self.pending and self.pending[0].at_s <= elapsed:
            fault = self.pending.pop(0)
            entry: dict[str, Any] = {"action": fault.action, "node": fault.node, "at_s": round(elapsed, 4),
                                     "planned_s": fault.at_s, "wall_time": time.time()}  # fmt: skip
            current = [p for p in self.procs if p.name == fault.node and p.poll() is None]
            if fault.action == "kill":
                self._kill(current, entry)
            elif current:
                entry["note"] = "still running; not restarted"
            else:
                old = next(p for p in self.procs if p.name == fault.node)
                i = self.restarts[fault.node] = self.restarts.get(fault.node, 0) + 1
                new = self.relaunch(fault.node, old.command, f"{fault.node}.restart{i}")
                graph.append(new)
                entry["pid"] = new.popen.pid
            self.done.append(entry)
            what = {"kill": "SIGKILL", "restart": "restart"}.get(fault.action, fault.action)
            detail = f" (pid {entry['pid']})" if "pid" in entry else f" ({entry.get('note', '')})"
            print(f"[run_graph] fault: {what} {fault.node}{detail} {elapsed:.2f} s after the plant started", flush=True)

    @staticmethod
    def _kill(current: list[Proc], entry: dict[str, Any]) -> None:
        for p in current:
            p.killed = True
            with contextlib.suppress(ProcessLookupError):
                p.popen.send_signal(signal.SIGKILL)
            entry["pid"] = p.popen.pid
        if not current:
            entry["note"] = "not running"

    def not_done(self) -> list[str]:
        """One notice per fault the run ended before."""
        return [f"--{f.action} {f.node}@{f.at_s:g} did not happen: the run ended first" for f in self.pending]
