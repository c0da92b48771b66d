"""The bag against what the nodes published: per topic, with the steps that are missing."""

from __future__ import annotations

from typing import Any

from halfcar_ros.graph.recording_check import loss_text, order_text, recording_check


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


def test_steps_recorded_twice_or_late_are_counted_and_named() -> None:
    """The recorder's step check saw a state again (k below the next expected): nothing is missing, but
    the bag is not the stream as published, and the line says where."""
    gaps = {"/halfcar/state": {"missing": 0, "gaps": [], "out_of_order": 2}}
    check = recording_check(_nodes({**FULL, "/halfcar/state": 103}, gaps))
    assert check is not None and check["complete"] and check["missing"] == 0 and check["out_of_order"] == 2
    assert check["topics"]["/halfcar/state"]["out_of_order"] == 2
    assert "out_of_order" not in check["topics"]["/halfcar/road"]
    assert order_text(check) == (
        "the bag holds messages recorded twice or after a later step (the recorder's step check): /halfcar/state 2"
    )
    assert recording_check(_nodes(FULL))["out_of_order"] == 0  # type: ignore[index]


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


def test_two_hosts_the_other_hosts_missing_messages_are_the_links() -> None:
    """The controller on the other host: its lost commands are counted as the link's; the bag is incomplete."""
    remote = frozenset({"controller"})
    check = recording_check(_nodes({**FULL, "/halfcar/command": 97}), remote)
    assert check is not None and not check["complete"]
    assert check["missing"] == 3 and check["missing_over_link"] == 3
    assert check["topics"]["/halfcar/command"]["over_link"] == 3
    assert loss_text(check, over_link=True) == (
        "over the link, the bag lacks messages the other host published: /halfcar/command 3 of 100"
    )
    # a loss on the recorder's own host is not the link's
    mixed = recording_check(_nodes({**FULL, "/halfcar/command": 97, "/halfcar/state": 100}), remote)
    assert mixed is not None and mixed["missing"] == 4 and mixed["missing_over_link"] == 3
    assert "over_link" not in mixed["topics"]["/halfcar/state"]


def test_remote_nodes_are_those_beside_which_the_recorder_is_not() -> None:
    from halfcar_ros.graph.summary import remote_nodes

    placement = {"rig": ["plant_simulator", "power_monitor", "recorder", "road_profile"], "ecu": ["controller"]}
    assert remote_nodes({"placement": placement}) == frozenset({"controller"})
    assert remote_nodes(None) == frozenset()
