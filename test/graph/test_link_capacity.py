"""The verdict on a realtime two-host run's link, from the plant's figures (fallback windows and steps)."""

from __future__ import annotations

from typing import Any

from halfcar_ros.core.params import defaults
from halfcar_ros.graph.link_capacity import (
    FALLBACK_SHARE_LIMIT,
    LATE_RECOVERY_S,
    excused_steps,
    late_spans,
    link_verdict,
)

REALTIME = defaults().with_values(runnable=True, **{"sim.mode": "realtime", "sim.duration": 10.0})


def _plant(windows: list[list[float]], steps: int = 10000) -> dict[str, Any]:
    fallback = sum(round((b - a) / 1e-3) for a, b in windows)
    return {"steps_done": steps, "fallback_steps": fallback, "fallback_episodes": len(windows),
            "fallback_windows": windows, "command_age_p50_ms": 1.0, "command_age_p99_ms": 2.0}  # fmt: skip


def test_windows_of_a_partition_and_its_recovery_are_excused() -> None:
    partitions = [(3.0, 5.0)]
    assert excused_steps([[3.006, 5.010]], partitions, [], 1e-3) == 2004
    assert excused_steps([[5.9, 5.95]], partitions, [], 1e-3) == 50  # begins within the recovery second
    assert excused_steps([[1.0, 1.2], [6.5, 6.6]], partitions, [], 1e-3) == 0


def test_windows_the_plants_own_deadline_misses_explain_are_excused() -> None:
    plant = {"deadline_miss_windows": [{"tick": 2000, "misses": 41, "at_s": 2.0, "duration_ms": 41.0}]}
    [(a, b)] = late_spans(plant, REALTIME)
    assert a == 2.0 and abs(b - (2.0 + 0.042 + 0.005)) < 1e-12
    assert excused_steps([[2.005, 2.05], [2.2, 2.25]], [], [(a, b)], 1e-3) == 45


def test_a_long_window_that_began_at_a_miss_is_the_links_past_the_recovery() -> None:
    """A link too slow for the streams from the start, the window opening at a one-tick miss at 15 ms:
    only the miss's span and LATE_RECOVERY_S are the plant's, the other 2.9 s the link's."""
    plant = {"deadline_miss_windows": [{"tick": 15, "misses": 1, "at_s": 0.015, "duration_ms": 1.1}]}
    late = late_spans(plant, REALTIME)
    [(a, b)] = late
    assert excused_steps([[0.015, 3.0]], [], late, 1e-3) == round((b + LATE_RECOVERY_S - a) / 1e-3) == 27
    verdict = link_verdict({**_plant([[0.015, 3.0]], steps=3000), **plant}, REALTIME, [])
    assert verdict is not None and verdict["carried"] is False
    assert verdict["link_fallback_share"] == (2985 - 27) / 3000


def test_a_partitioned_run_whose_loop_held_otherwise_carried_the_streams() -> None:
    partition = {"fault": "partition", "started_s": 3.0, "ended_s": 5.0}
    verdict = link_verdict(_plant([[3.006, 5.010], [8.0, 8.05]]), REALTIME, [partition])
    assert verdict is not None and verdict["carried"] is True and verdict["text"] is None
    assert verdict["link_fallback_share"] == 50 / 10000


def test_too_many_passive_steps_are_said_in_one_line_naming_the_rate() -> None:
    rate = {"fault": "rate", "rate": "1mbit", "dropped_packets": 1234, "started_s": -2.0, "ended_s": 11.0}
    verdict = link_verdict(_plant([[0.1, 9.9]]), REALTIME, [rate])
    assert verdict is not None and verdict["carried"] is False
    assert verdict["link_fallback_share"] > FALLBACK_SHARE_LIMIT
    assert verdict["text"] == (
        "the link did not carry the state and command streams: 98.0 % of the steps ran passive outside the "
        "plant's own deadline misses (command older than sim.command_timeout = 5 ms; allowed 1 %), command age "
        "p50 1.0 ms, p99 2.0 ms (--link-rate 1mbit: tbf dropped 1234 packets)"
    )


def test_no_verdict_for_lockstep_or_without_a_plant_summary() -> None:
    assert link_verdict(_plant([]), defaults(), []) is None
    assert link_verdict(None, REALTIME, []) is None
