"""summary.json's warnings: a realtime plant that missed more than 1 % of its ticks, a node that rejoined,
a node whose last messages a reader had not acknowledged, a bag lacking a killed controller's last commands."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from halfcar_ros.graph.summary import (
    LATE_TICKS_WARNING,
    killed_writers_commands,
    late_ticks_text,
    rejoin_text,
    unacknowledged_warning,
)


def test_more_than_one_percent_of_late_ticks_is_a_warning_naming_the_rate_and_the_cpu() -> None:
    text = late_ticks_text({"deadline_misses": 554, "ticks": 30001.0}, 1000.0, {"cores": 1.72})
    assert text is not None
    assert text.startswith("plant_simulator: 554 of 30001 ticks (1.85 %) missed their deadline, more than 1 %: ")
    assert "the machine did not hold 1000 Hz (the graph used 1.72 cores of " in text
    assert "cores of" not in (late_ticks_text({"deadline_misses": 554, "ticks": 30001.0}, 1000.0, None) or "")


def test_more_cores_than_cpus_over_the_loop_is_named_as_work_after_it() -> None:
    cpus = len(os.sched_getaffinity(0))
    plant = {"deadline_misses": 554, "ticks": 30001.0}
    over = late_ticks_text(plant, 20000.0, {"cores": cpus + 0.39})
    assert over is not None
    assert f"(the graph used {cpus + 0.39:.2f} cores of {cpus}: its observers worked on after the loop)" in over
    assert "after the loop" not in (late_ticks_text(plant, 20000.0, {"cores": cpus - 0.28}) or "")


def test_up_to_one_percent_or_no_tick_counts_is_no_warning() -> None:
    assert LATE_TICKS_WARNING == 0.01
    assert late_ticks_text({"deadline_misses": 300, "ticks": 30000.0}, 1000.0, None) is None
    assert late_ticks_text({"deadline_misses": 301, "ticks": 30000.0}, 1000.0, None) is not None
    assert late_ticks_text({"steps_done": 5000}, 1000.0, None) is None  # lockstep: no ticks
    assert late_ticks_text(None, 1000.0, None) is None  # a killed plant


def test_a_node_that_started_again_on_a_new_participant_is_a_warning() -> None:
    assert rejoin_text("controller", {"rejoins": 0}) is None
    assert rejoin_text("controller", {"steps_done": 10}) is None
    once = rejoin_text("controller", {"rejoins": 1})
    assert once is not None and once.startswith("controller: heard nothing from the plant and started again on a ")
    assert "participant once (rejoins;" in once and "doc/faults.md" in once
    assert "participant 2 times" in (rejoin_text("controller", {"rejoins": 2}) or "")


def test_a_node_whose_last_messages_a_reader_had_not_acknowledged_is_a_warning_naming_the_topics() -> None:
    entry = {"unacknowledged": ["/halfcar/state", "/halfcar/clock"], "ack_wait_s": 5.002}
    assert unacknowledged_warning("plant_simulator", entry) == (
        "plant_simulator: /halfcar/state, /halfcar/clock: not every reader had acknowledged the last messages "
        "5 s after the end; a reader may never get them (doc/faults.md#lost-messages)"
    )
    assert unacknowledged_warning("plant_simulator", {"ack_wait_s": 0.05}) is None
    assert unacknowledged_warning("plant_simulator", {"unacknowledged": []}) is None


def _check(bag: Path, keep: Any) -> tuple[dict[str, Any], list[str]]:
    from halfcar_ros.analysis.synthetic import synthetic_rows
    from halfcar_ros.bag.record import write_topic_rows
    from halfcar_ros.core.params import defaults
    from halfcar_ros.topics import COMMAND

    params = defaults().with_values(runnable=True, **{"sim.duration": 0.2})
    rows = synthetic_rows(params, "composite")
    rows[COMMAND.name] = rows[COMMAND.name][keep(rows[COMMAND.name][:, 1])]
    write_topic_rows(bag, rows)
    check: dict[str, Any] = {
        "topics": {COMMAND.name: {"published": None, "recorded": 0, "missing": None}},
        "missing": 0,
        "missing_over_link": 0,
        "complete": True,
    }
    warnings: list[str] = []
    killed_writers_commands(check, bag, params.sim.dt, warnings)
    return check, warnings


def test_a_bag_lacking_commands_the_plant_applied_is_incomplete_with_one_warning(tmp_path: Path) -> None:
    """A real bag (states of a 0.2 s run, commands 100-119 left out): counted as the killed writers'."""
    check, warnings = _check(tmp_path / "lacking", lambda k: (k < 100) | (k >= 120))
    entry = check["topics"]["/halfcar/command"]
    assert entry["missing"] == 20 and check["missing"] == 20 and check["missing_of_killed_writers"] == 20
    assert entry["applied_not_recorded"]["t_from"] == 0.1 and np.isclose(entry["applied_not_recorded"]["t_to"], 0.119)
    assert check["complete"] is False
    assert warnings == [
        "the bag lacks 20 commands the plant applied (t = 0.100 to 0.119 s; a writer killed before the recorder "
        "had them loses its last ones) (the bag is incomplete: analyze needs --partial)"
    ]
    whole, none = _check(tmp_path / "whole", lambda k: k >= 0)
    assert none == [] and whole["complete"] is True
    assert "applied_not_recorded" not in whole["topics"]["/halfcar/command"]


def test_a_bag_that_cannot_be_read_is_said_so_and_not_counted(tmp_path: Path) -> None:
    check: dict[str, Any] = {"topics": {}, "missing": 0, "missing_over_link": 0, "complete": True}
    warnings: list[str] = []
    killed_writers_commands(check, tmp_path / "no_bag", 0.001, warnings)
    assert check == {"topics": {}, "missing": 0, "missing_over_link": 0, "complete": True}
    assert len(warnings) == 1 and warnings[0].startswith("the bag's commands could not be checked against the plant's")
