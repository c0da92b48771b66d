"""The graph bench's verdicts: every goal of the CPU issue, per form and load, from the runs' figures."""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path
from typing import Any

import pytest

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
    assert v["realtime_incomplete_bags[separate,alone]"] == {"value": 0, "max": 0, "failed_runs": 0, "met": True}
    assert v["realtime_incomplete_bags[separate,two_hogs]"]["value"] == 1
    assert not v["realtime_incomplete_bags[composed,two_hogs]"]["met"]  # no run: nothing shows the bag complete


def _lock_row(ratio: float | None, failed: str | None = None) -> dict[str, Any]:
    return {"ratio": ratio, "step_time_us": None if ratio is None else 200.0 * ratio, "ping_pong_us": 200.0,
            "ping_pong_cpu_us_per_round_trip": 150.0, "cpu_us_per_step": None if failed else 300.0,
            "cpu_s_by_process": None if failed else {"plant_simulator": 1.5}, "failed": failed}  # fmt: skip


def test_a_failed_lockstep_run_is_listed_left_out_of_the_medians_and_fails_its_goals() -> None:
    rows = [_lock_row(1.2), _lock_row(None, "lockstep timeout: no command"), _lock_row(1.25)]
    figure = graph.lockstep_figure(rows, 5000.0)
    assert figure["failures"] == ["lockstep timeout: no command"]
    assert figure["ratio_median"] == 1.225 and figure["cpu_us_per_step_median"] == 300.0
    assert figure["cpu_us_per_step_by_process"] == {"plant_simulator": 300.0}
    assert figure["cpu_over_ping_pong_cpu"] == 2.0  # 300 us a step over the ping-pong's 150 us a round trip
    assert graph.lockstep_figure([_lock_row(None, "x")], 5000.0)["ratio_median"] is None
    rt = {"cores": 0.5, "period_error_p99_ms": 0.05, "deadline_miss_fraction": 0.0, "fallback_fraction": 0.0,
          "recording_complete_by_run": [True]}  # fmt: skip
    results = {
        "lockstep": {"separate": figure, "composed": graph.lockstep_figure(rows[:1], 5000.0)},
        "realtime": {f"{form}_{hogs}": rt for form in graph.FORMS for hogs in ("alone", "two_hogs")},
    }
    v = graph.verdicts(results)
    assert v["lockstep_over_ping_pong[separate]"] == {"value": 1.225, "max": 1.3, "failed_runs": 1, "met": False}
    assert not v["lockstep_cpu_us_per_step[separate]"]["met"]
    assert v["lockstep_over_ping_pong[composed]"]["met"] and v["realtime_cores[separate,alone]"]["met"]


def test_a_failed_realtime_run_keeps_its_figures_counts_as_the_worst_and_fails_its_goals() -> None:
    def run(misses: float | None, failed: str | None = None) -> dict[str, Any]:
        return {"deadline_miss_fraction": misses, "period_error_p99_ms": 0.05, "fallback_steps": 0, "ticks": 30001,
                "cpu": {"cores": 0.6}, "recording_complete": failed is None, "failed": failed,
                "kept": None if failed is None else "/tmp/bench_graph_x"}  # fmt: skip

    figure = graph.realtime_figure([run(0.002), run(None, "power_monitor did not stop"), run(0.001)])
    assert figure["deadline_miss_fraction"] == 0.002  # the median, the run with no figure the worst
    assert figure["deadline_miss_fraction_by_run"] == [0.002, None, 0.001]
    assert figure["failures"] == ["power_monitor did not stop"] and figure["kept"] == ["/tmp/bench_graph_x"]
    assert figure["recording_complete_by_run"] == [True, False, True]
    good = graph.realtime_figure([run(0.0)])
    lock = {"ratio_median": 1.0, "cpu_us_per_step_median": 300.0}
    v = graph.verdicts({
        "lockstep": {form: lock for form in graph.FORMS},
        "realtime": {"separate_alone": {**good, "failures": ["x"]}, "separate_two_hogs": good,
                     "composed_alone": good, "composed_two_hogs": good},
    })  # fmt: skip
    assert not v["realtime_miss_fraction[separate,alone]"]["met"]
    assert v["realtime_miss_fraction[separate,alone]"]["failed_runs"] == 1
    assert v["realtime_miss_fraction[separate,two_hogs]"]["met"]


def test_a_run_that_fails_is_measured_with_its_error_line_and_its_folder_kept(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A real run_graph run that fails (the controller killed, the plant's lockstep timeout): the bench gets
    the plant's summary and the run's error line instead of an exception, and the run's folder stays for a
    person to read; a run that succeeds leaves nothing."""
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    plant = graph.run_graph(
        "lockstep", 3.0, 87, record=False,
        extra=("--kill", "controller@0.3", "-p", "sim.lockstep_timeout:=0.5"),
    )  # fmt: skip
    assert plant["failed"] is not None and "lockstep timeout" in plant["failed"], plant["failed"]
    assert "steps_done" in plant and plant["steps_done"] < 3000
    kept = Path(plant["kept"])
    assert kept.parent == tmp_path
    assert (kept / "run" / "summary.json").is_file() and (kept / "run" / "controller.log").is_file()
    assert graph.lockstep_row(plant, {"median_us": 200.0, "cpu_us_per_round_trip": 150.0})["kept"] == plant["kept"]
    shutil.rmtree(kept)

    done = graph.run_graph("lockstep", 0.5, 87, record=False)
    assert done["failed"] is None and done["kept"] is None
    assert list(tmp_path.iterdir()) == []
