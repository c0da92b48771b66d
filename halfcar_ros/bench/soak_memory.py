"""The soak's memory track: the resident size of every process of a run, sampled as it goes.

``VmRSS`` of ``/proc/<pid>/status`` for ``run_graph`` and every process below it, and the growth
of each from its first sample after the warm-up to its last before shutdown.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


@dataclass
class Sample:
    t: float  # s since the soak started
    rss_kb: int


@dataclass
class ProcTrack:
    """Memory samples of one process of the run."""

    pid: int
    name: str
    samples: list[Sample] = field(default_factory=list)


def read_rss_kb(pid: int) -> int | None:
    """``VmRSS`` of ``/proc/<pid>/status`` in kB (None if the process is gone)."""
    try:
        with open(f"/proc/{pid}/status", encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        return None
    return None


def _ppid(pid: int) -> int | None:
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    try:
        return int(text.rsplit(")", 1)[1].split()[1])
    except (IndexError, ValueError):
        return None


def _name(pid: int) -> str:
    """The halfcar_ros executable a process runs (``.../lib/halfcar_ros/<exe>`` in its command line)."""
    try:
        args = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return f"pid{pid}"
    for arg in args:
        text = arg.decode("utf-8", "replace")
        if "/lib/halfcar_ros/" in text:
            return text.rsplit("/", 1)[-1]
    return Path(args[0].decode("utf-8", "replace")).name if args and args[0] else f"pid{pid}"


def descendants(root: int) -> list[int]:
    """``root`` and every process below it (from the parent pids in ``/proc``)."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            parent = _ppid(int(entry))
            if parent is not None:
                children.setdefault(parent, []).append(int(entry))
    out, todo = [], [root]
    while todo:
        pid = todo.pop()
        out.append(pid)
        todo.extend(children.get(pid, ()))
    return out


def growth(track: ProcTrack, warmup_s: float, end_s: float) -> dict[str, Any]:
    """Memory growth of one process from its first sample at t >= warmup_s to its last at t <= end_s."""
    window = [s for s in track.samples if warmup_s <= s.t <= end_s]
    if len(window) < 2:
        return {"samples": len(window), "baseline_mb": None, "final_mb": None, "growth_mb": None, "growth_pct": None}
    base, last = window[0].rss_kb, window[-1].rss_kb
    return {
        "samples": len(window),
        "baseline_mb": round(base / 1024, 2),
        "final_mb": round(last / 1024, 2),
        "peak_mb": round(max(s.rss_kb for s in window) / 1024, 2),
        "growth_mb": round((last - base) / 1024, 2),
        "growth_pct": round(100.0 * (last - base) / base, 2) if base else None,
    }


class MemorySampler:
    """Samples the RSS of ``root`` and its descendants; says when every one of ``names`` is up."""

    def __init__(self, root: int, names: tuple[str, ...]) -> None:
        self.root = root
        self.names = names
        self.tracks: dict[int, ProcTrack] = {}
        self.all_up_at: float | None = None  # first sample with every named process alive [s]
        self.last_up_at: float | None = None  # last such sample [s]

    def sample(self, t: float) -> bool:
        """One sample at ``t`` s; True the first time every named process is up."""
        alive = set()
        for pid in descendants(self.root):
            rss = read_rss_kb(pid)
            if rss is None:
                continue
            track = self.tracks.get(pid)
            if track is None:
                track = self.tracks[pid] = ProcTrack(pid, _name(pid) if pid != self.root else "run_graph")
            elif pid != self.root and track.name not in self.names:
                # first sampled between its fork and its exec, it had its parent's command line
                track.name = _name(pid)
            track.samples.append(Sample(round(t, 3), rss))
            alive.add(track.name)
        if not all(name in alive for name in self.names):
            return False
        first = self.all_up_at is None
        if first:
            self.all_up_at = t
        self.last_up_at = t
        return first
