"""Machine-stall probe: was a realtime deadline miss ours, or the machine's?

``python -m halfcar_ros.graph.stall_probe --cpu N --out FILE [--duration S]`` (``run_graph
--stall-probe`` starts one per CPU).  The probe pins itself to one CPU, takes SCHED_FIFO
:data:`PROBE_PRIORITY` (above every node of the graph) where permitted, and sleeps
:data:`SLEEP_S` at a time.  A wake-up later than ``SLEEP_S + THRESHOLD_S`` is a *gap*: for that
long the highest-priority thread of that CPU could not run.  Inside the guest only interrupts and
non-preemptible kernel sections can hold such a thread off; on a virtual machine the usual cause
is the host descheduling the virtual CPU (doc/performance.md has what it saw here).

A gap is stored as ``[from, to]``: the probe's sleep started at ``from`` and it woke at ``to``
(CLOCK_MONOTONIC seconds, ``time.perf_counter``), so the stall lies inside that window.  A
:class:`~halfcar_ros.nodes.rate_loop.LoopStats` miss episode ``[due of the first missed tick, end of
the last]`` that overlaps a gap of any CPU coincided with a machine stall (:func:`attribute`).
A stall longer than ``SLEEP_S + THRESHOLD_S`` (0.7 ms) always contains a wake-up of the probe and
is seen; a plant tick misses its deadline after ~0.9 ms of delay (1 kHz).  On a quiet host gaps
cover well under 1 % of a run's time, so chance overlaps are rare; a noisy one can take a quarter of
it.  The attribution says how much of the run the gap windows covered (``probe_gap_coverage``).

Cost: ~2000 wake-ups per second per CPU of a few microseconds each at the top priority, which
raise a probed run's period error a little (doc/performance.md).
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import json
import math
import os
import signal
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

#: SCHED_FIFO priority of the probe: above the plant (50) and the controller (49).
PROBE_PRIORITY = 99
#: One sleep of the probe [s].
SLEEP_S = 0.0005
#: A wake-up this much later than the sleep asked for is a gap [s] (idle machine, 8 s at SCHED_FIFO
#: 99: 6 of 15 600 wake-ups were more than 0.1 ms late, 4 more than 0.2 ms, none more than 0.3 ms).
THRESHOLD_S = 0.0002
#: What the CLI prints once a SIGTERM or SIGINT would end it cleanly (its record written).
READY_LINE = "stall_probe: ready"
#: Gaps kept per probe (later ones counted only).
GAPS_KEPT = 100_000

_PR_SET_TIMERSLACK = 29


def _pin_and_prioritise(cpu: int | None, priority: int) -> str:
    """Pin to ``cpu`` and take SCHED_FIFO ``priority``; the scheduling actually obtained, as text."""
    if cpu is not None:
        os.sched_setaffinity(0, {cpu})
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None).prctl(_PR_SET_TIMERSLACK, 1, 0, 0, 0)
    if priority <= 0:
        return "normal"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        return f"normal (SCHED_FIFO {priority} not permitted: {exc})"
    return f"SCHED_FIFO {priority}"


def probe(
    cpu: int | None,
    duration_s: float | None = None,
    priority: int = PROBE_PRIORITY,
    sleep_s: float = SLEEP_S,
    threshold_s: float = THRESHOLD_S,
    should_stop: Any = None,
) -> dict[str, Any]:
    """Sleep-and-check on ``cpu`` until ``duration_s`` has passed or ``should_stop()``; the record."""
    scheduling = _pin_and_prioritise(cpu, priority)
    perf = time.perf_counter
    started = perf()
    end = started + duration_s if duration_s is not None else float("inf")
    gaps: list[list[float]] = []
    count = 0
    wakeups = 0
    limit = sleep_s + threshold_s
    while True:
        t = perf()
        if t >= end or (should_stop is not None and should_stop()):
            break
        time.sleep(sleep_s)
        woke = perf()
        wakeups += 1
        if woke - t > limit:
            count += 1
            if len(gaps) < GAPS_KEPT:
                gaps.append([t, woke])
    return {
        "cpu": cpu,
        "scheduling": scheduling,
        "sleep_s": sleep_s,
        "threshold_s": threshold_s,
        "perf_from": started,
        "perf_to": perf(),
        "wakeups": wakeups,
        "gap_count": count,
        "gaps": gaps,
    }


def is_finite_number(value: object) -> bool:
    """A finite int or float (not a bool): what a JSON figure must be to be used."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def record_problem(record: object) -> str | None:
    """None if ``record`` is a probe record :func:`attribute` can use, else what is wrong with it."""
    if not isinstance(record, Mapping):
        return "not a JSON object"
    for key in ("perf_from", "perf_to"):
        if not is_finite_number(record.get(key)):
            return f"'{key}' is not a finite number"
    gaps = record.get("gaps")
    if not isinstance(gaps, list) or not all(
        isinstance(gap, list) and len(gap) == 2 and all(is_finite_number(x) for x in gap) for gap in gaps
    ):
        return "'gaps' is not a list of [from, to] pairs of numbers"
    return None


def gap_stats(record: Mapping[str, Any]) -> dict[str, float]:
    """A probe record's gaps in numbers: count, max and total time held off beyond the sleep [ms]."""
    sleep_s = float(record.get("sleep_s", SLEEP_S))
    excess = [max(0.0, b - a - sleep_s) for a, b in record.get("gaps", [])]
    return {
        "gaps": float(record.get("gap_count", len(excess))),
        "gap_max_ms": 1e3 * max(excess, default=0.0),
        "held_off_ms": 1e3 * sum(excess),
    }


def _union_length(intervals: Sequence[tuple[float, float]]) -> float:
    total = 0.0
    current: tuple[float, float] | None = None
    for a, b in sorted(intervals):
        if current is None or a > current[1]:
            if current is not None:
                total += current[1] - current[0]
            current = (a, b)
        else:
            current = (current[0], max(current[1], b))
    return total + (current[1] - current[0] if current is not None else 0.0)


def at_top_priority(record: Mapping[str, Any]) -> bool:
    """Whether the probe ran under SCHED_FIFO (else its gaps include the guest's own scheduling)."""
    return str(record.get("scheduling", "")).startswith("SCHED_FIFO")


def attribute(
    windows: Sequence[Mapping[str, Any]],
    probes: Sequence[Mapping[str, Any]],
    within: tuple[float, float] | None = None,
) -> dict[str, Any]:
    """Which deadline-miss episodes (``LoopStats.miss_windows()``) overlap a probe gap of any CPU.

    ``probes`` are valid records (:func:`record_problem`).  Returns the episode and miss counts, how
    many coincided with a machine stall, each probe's gap statistics, and ``probe_gap_coverage``:
    the share of ``within`` (the loop's time; default: the probes' lifetime) inside the union of
    the gap windows of all CPUs.  An unrelated episode of length L overlaps a gap by chance with
    probability about ``coverage + gaps * L / span``.  Without probes, or with a probe that did not
    run under SCHED_FIFO, the attribution figures are None (its gaps would not be the machine's).
    """
    misses = sum(int(window["misses"]) for window in windows)
    out: dict[str, Any] = {
        "episodes": len(windows),
        "misses": misses,
        "episodes_in_machine_stalls": None,
        "misses_in_machine_stalls": None,
        "misses_outside_machine_stalls": None,
        "probe_gap_coverage": None,
        "probes": [{"cpu": r.get("cpu"), "scheduling": r.get("scheduling"), **gap_stats(r)} for r in probes],
    }
    out["gaps"] = int(sum(p["gaps"] for p in out["probes"]))
    out["gap_max_ms"] = max((p["gap_max_ms"] for p in out["probes"]), default=0.0)
    if not probes or not all(at_top_priority(r) for r in probes):
        return out
    if within is None:
        within = (min(float(r["perf_from"]) for r in probes), max(float(r["perf_to"]) for r in probes))
    gaps = [(float(a), float(b)) for record in probes for a, b in record["gaps"]]
    explained_episodes = explained_misses = 0
    for window in windows:
        lo, hi = float(window["perf_from"]), float(window["perf_to"])
        if any(a <= hi and b >= lo for a, b in gaps):
            explained_episodes += 1
            explained_misses += int(window["misses"])
    lo, hi = within
    clipped = [(max(a, lo), min(b, hi)) for a, b in gaps if b > lo and a < hi]
    out.update(
        episodes_in_machine_stalls=explained_episodes,
        misses_in_machine_stalls=explained_misses,
        misses_outside_machine_stalls=misses - explained_misses,
        probe_gap_coverage=_union_length(clipped) / (hi - lo) if hi > lo else None,
    )
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="stall_probe", description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--cpu", type=int, help="CPU to pin to (default: not pinned)")
    parser.add_argument("--out", required=True, help="JSON file to write at the end")
    parser.add_argument("--duration", type=float, help="seconds (default: until SIGTERM or SIGINT)")
    parser.add_argument("--priority", type=int, default=PROBE_PRIORITY, help="SCHED_FIFO priority (0: normal)")
    args = parser.parse_args(argv)
    if args.cpu is not None and args.cpu not in os.sched_getaffinity(0):
        parser.error(f"--cpu {args.cpu}: allowed: one of {sorted(os.sched_getaffinity(0))}")
    if args.duration is not None and not 0.0 < args.duration < float("inf"):
        parser.error(f"--duration {args.duration:g}: allowed: a finite number of seconds > 0")
    if not 0 <= args.priority <= 99:
        parser.error(f"--priority {args.priority}: allowed: an integer 0..99")
    stop = {"flag": False}

    def on_signal(_signum: int, _frame: object) -> None:
        stop["flag"] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    print(READY_LINE, flush=True)  # from here on a SIGTERM ends the probe with its record written
    record = probe(args.cpu, args.duration, args.priority, should_stop=lambda: stop["flag"])
    out = Path(args.out)
    partial = out.with_name(f".{out.name}.partial")
    partial.write_text(json.dumps(record) + "\n", encoding="utf-8")
    partial.replace(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
