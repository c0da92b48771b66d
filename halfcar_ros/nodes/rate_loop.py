"""The realtime nodes' wall-clock loop and its timing statistics (period error, lateness, deadline misses)."""

from __future__ import annotations

import contextlib
import ctypes
import gc
import math
import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np


def set_timer_slack(ns: int = 1) -> None:
    """Make sleeps wake up on time (Linux default timer slack is 50 us)."""
    with contextlib.suppress(Exception):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(29, ns, 0, 0, 0)  # PR_SET_TIMERSLACK


#: Deadline-miss episodes a :class:`LoopStats` keeps with their times (later ones are counted only).
MISS_EPISODES_KEPT = 1000


class LoopStats:
    """Timing of a :class:`RateLoop`: per-tick start and lateness [s], in preallocated arrays.

    ``capacity`` ticks are kept (no memory growth during a run); later ticks are counted only.
    """

    def __init__(self, capacity: int = 1_000_000) -> None:
        # np.full, not np.zeros: zeros come from calloc, whose pages the kernel maps only when first
        # written, so RSS would grow tick by tick (16 B per tick: ~10 MB in a 10-minute soak)
        self.starts = np.full(max(capacity, 2), 0.0)
        self.lateness = np.full(max(capacity, 2), 0.0)
        self.n = 0
        self.ticks = 0
        self.deadline_misses = 0
        #: runs of consecutive missed ticks: [first tick, misses, due of the first, end of the last
        #: (CLOCK_MONOTONIC s, ``time.perf_counter``), max lateness [s]], the first MISS_EPISODES_KEPT
        self.miss_episodes: list[list[float]] = []
        self.miss_episode_count = 0
        self._last_miss = -2
        #: garbage collections during the loop, by generation, and their pauses [s]
        self.gc_collections = [0, 0, 0]
        self.gc_pause_max = 0.0
        self.gc_pause_total = 0.0
        self._gc_started = 0.0
        #: sleeps of a loop behind its schedule after its late ticks (:meth:`RateLoop.yield_after`), and their total [s]
        self.overload_yields = 0
        self.overload_yield_s = 0.0

    def on_gc(self, phase: str, info: dict[str, int]) -> None:
        """``gc.callbacks`` hook: count collections and time their pauses."""
        if phase == "start":
            self._gc_started = time.perf_counter()
            return
        pause = time.perf_counter() - self._gc_started
        self.gc_collections[min(int(info.get("generation", 0)), 2)] += 1
        self.gc_pause_total += pause
        self.gc_pause_max = max(self.gc_pause_max, pause)

    def add(self, start: float, late: float) -> None:
        self.ticks += 1
        if self.n < self.starts.size:
            self.starts[self.n] = start
            self.lateness[self.n] = late
            self.n += 1

    def add_miss(self, tick: int, due: float, end: float, late: float) -> None:
        """Counted tick ``tick`` (0: the first; due at ``due``, late by ``late``) ended at ``end``,
        after its deadline."""
        self.deadline_misses += 1
        if tick == self._last_miss + 1 and self.miss_episode_count:
            if self.miss_episode_count > len(self.miss_episodes):  # an episode beyond the kept ones
                self._last_miss = tick
                return
            episode = self.miss_episodes[-1]
            episode[1] += 1
            episode[3] = end
            episode[4] = max(episode[4], late)
        else:
            self.miss_episode_count += 1
            if len(self.miss_episodes) < MISS_EPISODES_KEPT:
                self.miss_episodes.append([float(tick), 1.0, due, end, late])
        self._last_miss = tick

    def first_due(self) -> float | None:
        """When the first counted tick was due (CLOCK_MONOTONIC s); None before it."""
        return float(self.starts[0] - self.lateness[0]) if self.n else None

    def miss_windows(self) -> list[dict[str, float]]:
        """The kept miss episodes: ``tick`` counted from the first counted tick (the plant's step),
        ``at_s`` from that tick's due time, ``perf_from``/``perf_to`` on CLOCK_MONOTONIC
        (``time.perf_counter``: the clock a machine-stall probe stamps its gaps with)."""
        origin = self.first_due() or 0.0
        return [
            {
                "tick": int(tick),
                "misses": int(misses),
                "at_s": round(due - origin, 6),
                "duration_ms": round((end - due) * 1e3, 4),
                "late_max_ms": round(late * 1e3, 4),
                "perf_from": due,
                "perf_to": end,
            }
            for tick, misses, due, end, late in self.miss_episodes
        ]

    def report(self, period: float) -> dict[str, Any]:
        if self.n < 2:
            return {"ticks": float(self.ticks)}
        starts = self.starts[: self.n]
        err = np.abs(np.diff(starts) - period)
        late = self.lateness[: self.n]
        return {
            "ticks": float(self.ticks),
            "period_error_p50_ms": float(np.percentile(err, 50) * 1e3),
            "period_error_p99_ms": float(np.percentile(err, 99) * 1e3),
            "period_error_max_ms": float(err.max() * 1e3),
            "lateness_p99_ms": float(np.percentile(late, 99) * 1e3),
            "lateness_max_ms": float(late.max() * 1e3),
            "deadline_misses": float(self.deadline_misses),
            "deadline_miss_fraction": float(self.deadline_misses / self.ticks),
            "deadline_miss_episodes": self.miss_episode_count,
            "deadline_miss_windows": self.miss_windows(),
            # the loop's counted time on CLOCK_MONOTONIC: first due to the last start plus a period
            "loop_perf_from": self.first_due(),
            "loop_perf_to": float(starts[-1]) + period,
            "gc_collections_by_generation": list(self.gc_collections),
            "gc_pause_max_ms": self.gc_pause_max * 1e3,
            "gc_pause_total_ms": self.gc_pause_total * 1e3,
            "overload_yields": self.overload_yields,
            "overload_yield_ms": self.overload_yield_s * 1e3,
        }


#: How often a node's loop gives the executor a turn (parameter services) [s]: ``spin_once(0)``
#: costs tens of microseconds even with nothing to do, more than a 1 kHz tick can spare.
SERVICE_PERIOD_S = 0.01
#: The earliest a RateLoop wakes before a tick [s] (its estimate of the wake-up latency, at most this).
MAX_LEAD_S = 0.0002
#: Weight of the newest wake-up in the latency estimate.
LEAD_GAIN = 0.05
#: CPU time [s] a loop may spend on ticks back to back (each a deadline miss) before it leaves its CPU
#: part of the time (:meth:`RateLoop.yield_after`).  A host's stalls are steal, not the thread's CPU
#: time, and catching up after one of 100 ms costs about 130 ticks' work (20-40 ms here): full speed.
BACK_TO_BACK_CPU_S = 0.05
#: The longest a deferred job waits for a gap of half a period before a tick [s]: then it runs anyway.
MAX_DEFER_S = 0.1


class RateLoop:
    """A precise wall-clock loop at ``rate_hz``: it sleeps to each tick, on an absolute schedule.

    rclpy timers at 1 kHz jitter by hundreds of microseconds (the executor's wait, callback
    dispatch, timer slack).  This loop keeps the schedule ``t0 + i h`` on ``time.perf_counter``
    itself: before each tick it sleeps (``clock_nanosleep``) until ``lead`` before the tick is
    due, then waits out the rest on the clock.  ``lead`` is a running estimate of how late a
    sleep wakes up (at most :data:`MAX_LEAD_S`), so the loop starts on time without spinning
    through the period.  Between ticks, at most every :data:`SERVICE_PERIOD_S` and only when the
    next tick is not near, the executor handles what is pending (parameter services); the node
    takes its inputs itself, in ``tick()``.  Timer slack is set to 1 ns and the garbage collector
    is frozen at the start (its collections and pauses are counted in the summary).

    Work that is not the tick's (a progress report: a log line, a status event) is passed to :meth:`defer`:
    it runs between ticks, where the next one is not near (or after :data:`MAX_DEFER_S` anyway), and at
    the end whatever is left.

    Tick i is *late* by ``start_i - (t0 + i h)``; its deadline is the start of the next period, so a
    tick whose work ends after ``t0 + (i + 1) h`` is a deadline miss.  A late loop does not skip
    ticks (simulated time must keep pace with wall time): it runs them back to back, each a miss.
    Under SCHED_FIFO, which this kernel does not throttle, back-to-back ticks hold the CPU for as
    long as the loop is behind, and the lower-priority nodes (road, power monitor, recorder) get none
    of it.  So once they have taken :data:`BACK_TO_BACK_CPU_S` of CPU, a SCHED_FIFO loop sleeps after
    each late tick (:meth:`yield_after`): still catching up if it can, else keeping pace with the graph.
    Under normal scheduling the kernel shares the CPU itself, and the loop does not sleep.
    """

    def __init__(self, rate_hz: float, capacity: int = 1_000_000) -> None:
        self.period = 1.0 / rate_hz
        self.stats = LoopStats(capacity)
        #: the current head start of a wake-up before its tick [s]
        self.lead = 0.0
        #: deferred jobs with when they were deferred (``time.perf_counter``), oldest first
        self.deferred: list[tuple[float, Callable[[], None]]] = []

    def defer(self, job: Callable[[], None]) -> None:
        """Run ``job`` between two ticks, not inside this one (see the class's docstring)."""
        self.deferred.append((time.perf_counter(), job))

    def run_deferred(self, now: float, gap_s: float) -> None:
        """The oldest deferred job, if the gap before the next tick is half a period or it has waited too long."""
        if self.deferred and (gap_s > self.period / 2 or now - self.deferred[0][0] > MAX_DEFER_S):
            self.deferred.pop(0)[1]()

    def run(
        self,
        executor: Any,
        tick: Callable[[], bool],
        should_stop: Callable[[], bool],
        between: Callable[[], None] | None = None,
    ) -> None:
        """Tick until ``should_stop()``; ``between()`` runs after each tick, before the loop sleeps (other
        work of the process: it delays the next tick only if it outlasts the period)."""
        set_timer_slack()
        gc.collect()
        gc.freeze()
        gc.callbacks.append(self.stats.on_gc)
        try:
            self._run(executor, tick, should_stop, between)
        finally:
            with contextlib.suppress(ValueError):
                gc.callbacks.remove(self.stats.on_gc)
        while self.deferred:  # the loop ended (not by an error, which a job must not hide): the rest now
            self.deferred.pop(0)[1]()

    def sleep_until(self, due: float) -> None:
        """Sleep until ``lead`` before ``due``, then wait on the clock until ``due``; update ``lead``."""
        perf = time.perf_counter
        target = due - self.lead
        remaining = target - perf()
        if remaining > 0.0:
            time.sleep(remaining)
            woke = perf()
            latency = min(max(woke - target, 0.0), MAX_LEAD_S)
            self.lead += LEAD_GAIN * (latency - self.lead)
        while perf() < due:
            pass

    def yield_after(self, wall_s: float, cpu_s: float) -> None:
        """The sleep after a late tick that took ``wall_s`` (``cpu_s`` of it this thread's CPU).

        A tick shorter than the period leaves the loop able to catch up: it sleeps half the slack,
        catching up at half the pace.  A longer one cannot be caught up: the loop is overloaded and
        sleeps as long as the tick worked, half its CPU for the rest of the graph, falling further
        behind (every tick still a miss) instead of starving the nodes below it.
        """
        seconds = (self.period - wall_s) / 2 if wall_s < self.period else cpu_s
        time.sleep(seconds)
        self.stats.overload_yields += 1
        self.stats.overload_yield_s += seconds

    def _run(
        self,
        executor: Any,
        tick: Callable[[], bool],
        should_stop: Callable[[], bool],
        between: Callable[[], None] | None,
    ) -> None:
        period = self.period
        perf = time.perf_counter
        cpu = time.thread_time
        fifo = os.sched_getscheduler(0) == os.SCHED_FIFO  # the thread's policy, taken before the loop
        behind_from: float | None = None  # SCHED_FIFO: this thread's CPU time at the end of its first missed tick
        t0 = perf() + period
        serviced = perf()
        i = 0
        while not should_stop():
            due = t0 + i * period
            now = perf()
            if now - serviced >= SERVICE_PERIOD_S and due - now > period / 2:
                executor.spin_once(timeout_sec=0.0)
                serviced = now
            elif self.deferred:
                self.run_deferred(now, due - now)
            self.sleep_until(due)
            start = perf()
            cpu_start = cpu() if behind_from is not None else 0.0  # only a loop behind needs its CPU time
            counted = tick()
            end = perf()
            if counted:
                self.stats.add(start, start - due)
                if end > due + period:
                    self.stats.add_miss(self.stats.ticks - 1, due, end, start - due)
                    if fifo:
                        cpu_end = cpu()
                        if behind_from is None:
                            behind_from = cpu_end
                        elif cpu_end - behind_from > BACK_TO_BACK_CPU_S:
                            self.yield_after(end - start, cpu_end - cpu_start)
                else:
                    behind_from = None
            elif end > due + period:
                # an uncounted tick (before the start, or the start itself) has no simulated time to
                # keep pace with: the schedule moves on to the next period after it, keeping its phase
                t0 += math.ceil((end - due - period) / period) * period
            if between is not None:
                between()
            i += 1
