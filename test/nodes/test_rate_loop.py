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
    # no tick skipped: 6..10 ran right after the slow one, back to back (waiting a period for each would
    # take 25 ms more), then the schedule went on
    assert 0.030 <= ticks[10] - ticks[5] < 0.050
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
