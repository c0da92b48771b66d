"""The graph bench's verdicts: every goal of the CPU issue, per form and load, from the runs' figures."""

from __future__ import annotations

from typing import Any

from halfcar_ros.bench import graph


def _realtime(cores: float, misses: float, fallback: float | None, complete: list[bool | None]) -> dict[str, Any]:
    return {"cores": cores, "period_error_p99_ms": 0.05, "deadline_miss_fraction": misses,
            "fallback_fraction": fallback, "recording_complete_by_run": complete}  # fmt: skip


def test_each_goal_is_judged_on_its_figure_and_a_missing_figure_is_not_met() -> None:
    lock = {"cpu_us_per_step_median": 390.0, "ratio_median": 1.6}
    results = {
        "lockstep": {form: lock for form in graph.FORMS},
        "realtime": {
            "separate_alone": _realtime(0.8, 0.0005, 0.0, [True, True, True]),
            "separate_two_hogs": _realtime(0.85, 0.002, 0.006, [True, False, True]),
            "composed_alone": _realtime(0.5, 0.0, 0.0, [True]),
            "composed_two_hogs": _realtime(0.55, 0.0, None, []),
        },
    }
    v = graph.verdicts(results)
    assert v["lockstep_cpu_us_per_step[separate]"]["met"] and not v["lockstep_over_ping_pong[separate]"]["met"]
    assert not v["realtime_cores[separate,alone]"]["met"] and v["realtime_cores[composed,alone]"]["met"]
    assert v["realtime_miss_fraction[separate,alone]"]["met"]
    assert not v["realtime_miss_fraction[separate,two_hogs]"]["met"]
    assert v["realtime_fallback_fraction[separate,alone]"]["met"]
    assert not v["realtime_fallback_fraction[separate,two_hogs]"]["met"]
    assert not v["realtime_fallback_fraction[composed,two_hogs]"]["met"]  # no figure: not met
    assert v["realtime_incomplete_bags[separate,alone]"] == {"value": 0, "max": 0, "met": True}
    assert v["realtime_incomplete_bags[separate,two_hogs]"]["value"] == 1
    assert not v["realtime_incomplete_bags[composed,two_hogs]"]["met"]  # no run: nothing shows the bag complete
