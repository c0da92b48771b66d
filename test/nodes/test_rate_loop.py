"""The realtime loop: its schedule, late ticks and deadline-miss episodes."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

CONFIG = str(Path(__file__).resolve().parents[2] / "config" / "halfcar.yaml")


def test_loop_stats_groups_consecutive_misses_into_episodes_and_keeps_the_first(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from halfcar_ros.nodes import rate_loop

    monkeypatch.setattr(rate_loop, "MISS_EPISODES_KEPT", 2)
    stats = rate_loop.LoopStats(capacity=100)
    for i in range(20):
        stats.add(10.0 + 0.001 * i, 0.0)
    # ticks 3, 4, 5 (one episode), 9 (another), 12-13 (a third: counted, not kept)
    for tick, late in ((3, 0.0002), (4, 0.0009), (5, 0.0004), (9, 0.0), (12, 0.0), (13, 0.0)):
        due = 10.0 + 0.001 * tick
        stats.add_miss(tick, due, due + 0.0015, late)
    assert stats.deadline_misses == 6
    assert stats.miss_episode_count == 3
    windows = stats.miss_windows()
    assert [(w["tick"], w["misses"]) for w in windows] == [(3, 3), (9, 1)]
    first = windows[0]
    assert first["perf_from"] == pytest.approx(10.003) and first["perf_to"] == pytest.approx(10.0065)
    assert first["at_s"] == pytest.approx(0.003) and first["duration_ms"] == pytest.approx(3.5)
    assert first["late_max_ms"] == pytest.approx(0.9)
    report = stats.report(0.001)
    assert report["deadline_miss_episodes"] == 3 and report["deadline_miss_windows"] == windows


def test_rate_loop_runs_late_ticks_back_to_back_and_reports_them_as_one_episode() -> None:
    """A tick that takes 30 ms at 200 Hz: it and the five ticks due during it miss, in one episode."""
    import rclpy

    from halfcar_ros.nodes.rate_loop import RateLoop
    from halfcar_ros.nodes.runner import make_executor

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=89)
    executor = make_executor(context)
    loop = RateLoop(200.0)
    ticks: list[float] = []

    def tick() -> bool:
        ticks.append(time.perf_counter())
        if len(ticks) == 6:  # tick 5
            time.sleep(0.030)
        return True

    slack: list[float] = []  # before each tick: how long until it was due (<= 0: it was due already)
    wait = loop.sleep_until

    def sleep_until(due: float) -> None:
        slack.append(due - time.perf_counter())
        wait(due)

    loop.sleep_until = sleep_until  # type: ignore[method-assign]
    try:
        loop.run(executor, tick, lambda: len(ticks) >= 30)
    finally:
        executor.shutdown()
        rclpy.shutdown(context=context)
    assert len(ticks) == 30
    windows = loop.stats.miss_windows()
    # the episode holding tick 5 (it starts earlier, or ends later, where the machine stalled as well)
    stalled = next(w for w in windows if w["tick"] <= 5 < w["tick"] + w["misses"])
    assert stalled["tick"] + stalled["misses"] >= 11  # ticks 5..10 missed, in one episode
    assert stalled["duration_ms"] >= 30.0
    # no tick skipped: 6..10 were due when the slow one ended and ran back to back, without a wait
    assert all(s <= 0.0 for s in slack[6:11]), slack[:12]
    assert ticks[10] - ticks[5] >= 0.030
    assert loop.stats.deadline_misses >= 6


def test_deferred_work_runs_between_ticks_and_what_is_left_at_the_end() -> None:
    """A job deferred inside a tick runs after that tick, never inside one; the job of the last tick,
    whose loop stops right after it, runs once the loop has ended."""
    import rclpy

    from halfcar_ros.nodes.rate_loop import RateLoop
    from halfcar_ros.nodes.runner import make_executor

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=89)
    executor = make_executor(context)
    loop = RateLoop(500.0)
    events: list[str] = []
    ticks = 0

    def tick() -> bool:
        nonlocal ticks
        events.append("start")
        if ticks in (3, 19):
            loop.defer(lambda k=ticks: events.append(f"job {k}"))
        ticks += 1
        events.append("end")
        return True

    try:
        loop.run(executor, tick, lambda: ticks >= 20)
    finally:
        executor.shutdown()
        rclpy.shutdown(context=context)
    assert events.count("job 3") == 1 and events.count("job 19") == 1
    assert events[-1] == "job 19" and not loop.deferred
    inside = False
    for event in events:  # no job between a tick's start and its end
        assert not (inside and event.startswith("job")), events
        inside = event == "start" or (inside and event != "end")
    starts_before_job_3 = events[: events.index("job 3")].count("start")
    assert starts_before_job_3 >= 4  # after the tick that deferred it (the fourth)


#: A process pinned to ``cpu`` under SCHED_FIFO ``priority`` that counts on its CPU until its stdin is closed
#: (at most ``seconds``) and prints when it got the CPU (CLOCK_MONOTONIC, every 20 000 turns); exit 3 where
#: SCHED_FIFO is not permitted.  Its stdin is looked at between turns: a thread waiting on it would never run
#: beside a SCHED_FIFO thread of its own priority on the same CPU.
_COUNTER = """
import os, select, sys, time
cpu, priority, seconds = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
os.sched_setaffinity(0, {cpu})
try:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
except PermissionError:
    sys.exit(3)
print("ready", flush=True)
stamps, n, end = [], 0, time.perf_counter() + seconds
while time.perf_counter() < end:
    n += 1
    if n % 20000 == 0:
        stamps.append(time.perf_counter())
        if select.select([sys.stdin], [], [], 0)[0]:  # closed: the test is done with it
            break
print(" ".join(f"{s:.6f}" for s in stamps), flush=True)
"""

#: A RateLoop at 1 kHz pinned beside it at SCHED_FIFO 50, every tick two periods of work, for ``seconds``;
#: prints when its back-to-back ticks had taken four times BACK_TO_BACK_CPU_S, its end, and how often it yielded.
_OVERLOADED_LOOP = """
import os, sys, time
import rclpy
from halfcar_ros.nodes.rate_loop import BACK_TO_BACK_CPU_S, RateLoop
from halfcar_ros.nodes.runner import make_executor
cpu, seconds, domain = int(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3])
os.sched_setaffinity(0, {cpu})
os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
context = rclpy.Context()
rclpy.init(context=context, domain_id=domain)
executor = make_executor(context)
loop = RateLoop(1000.0)
def tick():
    start = time.perf_counter()
    while time.perf_counter() < start + 2 * loop.period:
        pass
    return True
begin = time.perf_counter()
loop.run(executor, tick, lambda: time.perf_counter() > begin + seconds)
print(loop.stats.starts[0] + 4 * BACK_TO_BACK_CPU_S, time.perf_counter(), loop.stats.overload_yields, flush=True)
"""


def test_an_overloaded_loop_leaves_its_cpu_to_lower_priority_threads() -> None:
    """Under SCHED_FIFO, which this kernel does not throttle, a loop whose ticks each take two periods
    would hold its CPU for as long as it ran.  Once its ticks back to back have taken BACK_TO_BACK_CPU_S it
    sleeps after each for as long as the tick worked, so a lower-priority process pinned to the same CPU
    keeps running (without the sleeps it gets no turn at all until the loop ends)."""
    import os
    import subprocess
    import sys

    cpu = max(os.sched_getaffinity(0))
    counter = subprocess.Popen(
        [sys.executable, "-c", _COUNTER, str(cpu), "10", "300"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert counter.stdin is not None and counter.stdout is not None
    if counter.stdout.readline().strip() != "ready":
        assert counter.wait(timeout=30) == 3
        pytest.skip("SCHED_FIFO is not permitted here")
    try:  # the counter counts for as long as the loop runs, however long its start takes on a loaded machine
        loop = subprocess.run(
            [sys.executable, "-c", _OVERLOADED_LOOP, str(cpu), "1.5", "89"],
            capture_output=True,
            text=True,
            timeout=120,
        )
    finally:
        counter.stdin.close()
    stamps = [float(s) for s in counter.stdout.readline().split()]
    assert counter.wait(timeout=60) == 0
    assert loop.returncode == 0, loop.stderr
    overloaded_from, loop_end, yields = loop.stdout.split()
    assert int(yields) > 100
    turns = [s for s in stamps if float(overloaded_from) < s < float(loop_end)]
    assert turns, (overloaded_from, loop_end, stamps)


#: A RateLoop at 100 Hz under SCHED_FIFO 50: ticks of half a period's CPU, and a 300 ms stall in the tenth
#: (wall time, no CPU time); prints its yields, its lateness after the stall and its least over the last
#: 100 of 400 ticks.
_STALLED_LOOP = """
import os, sys, time
import rclpy
from halfcar_ros.nodes.rate_loop import RateLoop
from halfcar_ros.nodes.runner import make_executor
os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
context = rclpy.Context()
rclpy.init(context=context, domain_id=int(sys.argv[1]))
executor = make_executor(context)
loop = RateLoop(100.0)
ticks = 0
def tick():
    global ticks
    ticks += 1
    if ticks == 10:
        time.sleep(0.3)
    begin = time.thread_time()
    while time.thread_time() < begin + loop.period / 2:
        pass
    return True
loop.run(executor, tick, lambda: ticks >= 400)
stats = loop.stats
print(stats.overload_yields, stats.lateness[12], stats.lateness[300:400].min(), flush=True)
"""


def test_a_loop_behind_after_a_stall_still_catches_up_while_it_leaves_cpu() -> None:
    """Ticks of half a period's work and a 300 ms stall in one: the SCHED_FIFO loop is 30 ticks behind, and
    its catch-up outlasts BACK_TO_BACK_CPU_S.  It then sleeps half of each tick's slack, not a tick's length
    (which at half a period would leave it 30 ticks behind for good), and is back on its schedule."""
    import subprocess
    import sys

    from halfcar_ros.nodes.scheduling import fifo_permitted

    if not fifo_permitted():
        pytest.skip("SCHED_FIFO is not permitted here")
    run = subprocess.run([sys.executable, "-c", _STALLED_LOOP, "89"], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    yields, behind, least = run.stdout.split()
    assert int(yields) > 0
    assert float(behind) > 0.25  # behind by the stall
    assert float(least) < 0.01  # and caught up: within one period of its schedule
