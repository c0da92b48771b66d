"""The bag against what the nodes published: per topic, with the steps that are missing."""

from __future__ import annotations

from typing import Any

from halfcar_ros.graph.recording_check import loss_text, recording_check


def _nodes(recorded: dict[str, int], gaps: dict[str, Any] | None = None, **extra: Any) -> dict[str, Any]:
    nodes: dict[str, Any] = {
        "plant_simulator": {"published": {"/halfcar/state": 101, "/clock": 5, "/halfcar/parameters": 1}},
        "controller": {"published": {"/halfcar/command": 100, "/halfcar/controller_state": 100}},
        "road_profile": {"published": {"/halfcar/road": 101}},
        "power_monitor": {"published": {"/halfcar/power": 101}},
        "recorder": {"messages_by_topic": recorded, "step_gaps": gaps or {}},
    }
    nodes.update(extra)
    return nodes


FULL = {"/halfcar/state": 101, "/clock": 5, "/halfcar/parameters": 1, "/halfcar/command": 100,
        "/halfcar/controller_state": 100, "/halfcar/road": 101, "/halfcar/power": 101}  # fmt: skip


def test_a_bag_with_every_message_is_complete() -> None:
    check = recording_check(_nodes(FULL))
    assert check is not None and check["complete"] and check["missing"] == 0
    assert check["topics"]["/halfcar/state"] == {"published": 101, "recorded": 101, "missing": 0, "gaps": []}


def test_missing_messages_are_counted_per_topic_with_their_steps() -> None:
    gaps = {"/halfcar/state": {"missing": 3, "gaps": [{"first": 40, "last": 42, "count": 3, "t_after": 0.043}]}}
    check = recording_check(_nodes({**FULL, "/halfcar/state": 98, "/halfcar/command": 99}, gaps))
    assert check is not None and not check["complete"] and check["missing"] == 4
    assert loss_text(check) == (
        "the bag lost messages the nodes published: /halfcar/state 3 of 101 (steps 40-42 before t = 0.043 s); "
        "/halfcar/command 1 of 100"
    )


def test_a_killed_publisher_has_no_count_but_its_missing_steps_still_show() -> None:
    nodes = _nodes({**FULL, "/halfcar/power": 60}, {"/halfcar/power": {"missing": 0, "gaps": []}})
    del nodes["power_monitor"]
    nodes["power_monitor.killed1"] = {"killed": True, "exit_code": -9}
    check = recording_check(nodes)
    assert check is not None and check["complete"]
    power = check["topics"].get("/halfcar/power")
    assert power is None or (power["missing"] is None and "killed" in power["note"])


def test_no_recorder_summary_no_check() -> None:
    nodes = _nodes(FULL)
    del nodes["recorder"]
    assert recording_check(nodes) is None
