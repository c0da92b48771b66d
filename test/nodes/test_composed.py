"""Composed turns: the nodes the loop waited on go first, the timed ones after.

The rig's three real nodes composed as ``rig_container`` composes them (road, power monitor, plant
in that order of creation), a scripted controller in the same process answering over DDS: in every
turn in which the loop waited on the plant's command, the plant took its turn before the road and
the power monitor, so their work never delays the plant's answer to a command.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Iterator
from typing import Any

from halfcar_ros.core.params import load_params
from halfcar_ros.nodes.composed import Composed
from halfcar_ros.nodes.runner import make_executor

from .test_faults import CONFIG, ScriptedController


def test_the_plant_takes_its_turn_before_the_timed_nodes() -> None:
    import rclpy

    from halfcar_ros.nodes.plant_simulator import PlantSimulatorNode
    from halfcar_ros.nodes.power_monitor import PowerMonitorNode
    from halfcar_ros.nodes.road_profile import RoadProfileNode

    overrides: dict[str, object] = {"sim.duration": 0.3, "controller.algorithm": "composite"}
    params = load_params(CONFIG, overrides=overrides)
    args = ["--ros-args", "--params-file", CONFIG, *(a for k, v in overrides.items() for a in ("-p", f"{k}:={v}"))]
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "OFF"
    context = rclpy.Context()
    rclpy.init(args=args, context=context, domain_id=69)
    road = RoadProfileNode(context=context, params_source=CONFIG)
    power = PowerMonitorNode(context=context, params_source=CONFIG)
    plant = PlantSimulatorNode(context=context, params_source=CONFIG)
    scripted = ScriptedController(context, params, None)
    executor = make_executor(context)
    for node in (road, power, plant, scripted.node):
        executor.add_node(node)
    turns: list[list[str]] = [[]]
    waited_on_command: list[bool] = []

    def traced(node: Any) -> None:
        wake = node.on_wake

        def on_wake() -> None:
            turns[-1].append(node.NODE_NAME)
            wake()

        node.on_wake = on_wake

    for node in (road, power, plant):
        traced(node)
    composed = Composed(context, executor, [road, power, plant])
    try:
        while not plant.done:
            waited_on_command.append(bool(plant.wait_inputs()))
            composed.step(timeout_s=0.005, service_every_s=0.0)
            turns.append([])
        assert plant.steps_done == params.sim.steps
    finally:
        executor.shutdown()
        for node in (road, power, plant, scripted.node):
            node.destroy_node()
        rclpy.shutdown(context=context)
    stepping = [turn for turn, waited in zip(turns, waited_on_command, strict=False) if waited]
    assert len(stepping) >= params.sim.steps // 2
    assert all(turn[0] == "plant_simulator" for turn in stepping), stepping[:5]
    assert all(
        turn == ["road_profile", "power_monitor", "plant_simulator"]
        for turn, waited in zip(turns, waited_on_command, strict=False)
        if not waited and len(turn) == 3
    )


@contextlib.contextmanager
def four_nodes(domain: int, duration: float, mode: str = "lockstep") -> Iterator[tuple[Composed, list[Any], Any]]:
    """road, power monitor, controller and plant (``mode``, composite) in one Composed loop, as
    graph_container makes it; yields the loop, the nodes (plant last) and the run's parameters."""
    import rclpy

    from halfcar_ros.nodes.controller import ControllerNode
    from halfcar_ros.nodes.plant_simulator import PlantSimulatorNode
    from halfcar_ros.nodes.power_monitor import PowerMonitorNode
    from halfcar_ros.nodes.road_profile import RoadProfileNode

    overrides: dict[str, object] = {"sim.duration": duration, "controller.algorithm": "composite", "sim.mode": mode}
    params = load_params(CONFIG, overrides=overrides)
    args = ["--ros-args", "--params-file", CONFIG, *(a for k, v in overrides.items() for a in ("-p", f"{k}:={v}"))]
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "OFF"
    context = rclpy.Context()
    rclpy.init(args=args, context=context, domain_id=domain)
    nodes: list[Any] = []
    executor = make_executor(context)
    try:
        for cls in (RoadProfileNode, PowerMonitorNode, ControllerNode, PlantSimulatorNode):
            nodes.append(cls(context=context, params_source=CONFIG))
            executor.add_node(nodes[-1])
        yield Composed(context, executor, nodes), nodes, params
    finally:
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.shutdown(context=context)


def test_a_turn_that_moved_messages_is_followed_by_one_without_a_wait_and_an_idle_turn_waits() -> None:
    """Four nodes in one loop, lockstep: after the start, the plant's command is in its reader when the
    turn that published it ends, so a step needs no ``rcl_wait``; with nothing to move (the run over),
    every turn waits (the loop does not spin)."""
    with four_nodes(88, 0.5) as (composed, nodes, params):
        plant = nodes[-1]
        waits = 0
        real_wait = composed.waiter.wait

        def counted_wait(subscriptions: Any, timeout_s: float) -> None:
            nonlocal waits
            waits += 1
            real_wait(subscriptions, timeout_s)

        composed.waiter.wait = counted_wait  # type: ignore[method-assign]
        turns = 0
        while not plant.done:
            composed.step(timeout_s=0.05, service_every_s=0.0)
            turns += 1
            if not plant.gate.started:
                waits = turns = 0  # counted from the start: discovery and the preload are not steps
        assert plant.steps_done == params.sim.steps
        assert turns >= params.sim.steps
        assert waits < params.sim.steps // 10, (waits, turns)
        # the others end once they have answered the plant's last state; then no turn moves a
        # message, and each one waits (at most its timeout) instead of spinning
        while not all(node.done for node in nodes):
            composed.step(timeout_s=0.05, service_every_s=0.0)
        composed.step(timeout_s=0.01, service_every_s=0.0)  # after the turn that moved the last message
        waits = 0
        for _ in range(5):
            composed.step(timeout_s=0.01, service_every_s=0.0)
        assert waits == 5


def test_sharing_a_loop_the_road_looks_for_the_end_of_the_run_every_poll_done_s_not_every_turn() -> None:
    """Every row out (a run shorter than the preload), the road still has a turn every step; it looks
    at the graph (is the plant's /clock still there?) at most once per POLL_DONE_S of them."""
    from halfcar_ros.nodes.road_profile import POLL_DONE_S

    with four_nodes(89, 1.0) as (composed, nodes, params):
        road, plant = nodes[0], nodes[-1]
        looks = 0
        real_count = road.count_publishers

        def counted(topic: str) -> int:
            nonlocal looks
            looks += 1
            return int(real_count(topic))

        road.count_publishers = counted
        turns = 0
        started = time.monotonic()
        while not road.done:
            composed.step(timeout_s=0.05, service_every_s=0.0)
            turns += plant.gate.started
        elapsed = time.monotonic() - started
        assert road.next_k == params.sim.steps + 1 and plant.steps_done == params.sim.steps
        assert turns >= params.sim.steps
        assert 1 <= looks <= elapsed / POLL_DONE_S + 2, (looks, turns, elapsed)


def test_sharing_a_realtime_loop_the_road_sends_one_row_per_tick_while_its_lead_is_full() -> None:
    """Realtime, four nodes on the plant's rate loop: the road learns the plant's step from /clock, every
    ``clock_publish_every`` ticks; each wake (each tick) publishes one row, more only while fewer than the
    lead are ahead, so the rows that a /clock makes due do not pile onto the next few ticks."""
    from halfcar_ros.nodes.road_profile import SHARED_WAKE_ROWS

    with four_nodes(87, 1.5, "realtime") as (composed, nodes, params):
        road, plant = nodes[0], nodes[-1]
        wakes: list[tuple[int, bool]] = []  # (rows the wake published, was the road behind its lead)
        real_wake = road.on_wake

        def traced() -> None:
            before, behind = road.next_k, road.next_k <= road.plant_k + road.lead
            real_wake()
            if plant.gate.started and road.next_k > before:
                wakes.append((road.next_k - before, behind))

        road.on_wake = traced
        composed.run(lambda: False)
        assert plant.steps_done == params.sim.steps and road.next_k == params.sim.steps + 1
        assert plant.road_holds == 0
        assert len(wakes) >= 50  # the run publishes rows at the plant's pace, wake by wake
        assert all(rows <= SHARED_WAKE_ROWS for rows, _behind in wakes)
        assert all(rows == 1 for rows, behind in wakes if not behind), sorted({r for r, b in wakes if not b})


def test_in_realtime_the_plant_holds_the_roads_rows_and_leaves_few_in_its_reader() -> None:
    """Realtime, four nodes on the plant's rate loop: the plant takes the road's rows into its own hand as
    they come (a few per tick), so past the start (the preload's extra burst, taken within some 50 ticks)
    its reader holds few unread ones; many would make each of the road's publishes cost more
    (doc/performance.md).  The rows still reach every step in order."""
    from halfcar_ros.nodes.plant_simulator import ROAD_TAKE_PER_STEP
    from halfcar_ros.nodes.road_profile import SHARED_WAKE_ROWS

    with four_nodes(147, 1.5, "realtime") as (composed, nodes, params):
        road, plant = nodes[0], nodes[-1]
        unread: list[int] = []  # rows published and neither used nor in the plant's hand, tick by tick
        real_tick = plant.tick

        def traced() -> bool:
            counted = real_tick()
            if plant.gate.started and not plant.done:
                unread.append(road.next_k - plant.runner.k - len(plant.road_rows))
            return counted

        plant.tick = traced
        composed.run(lambda: False)
        assert plant.steps_done == params.sim.steps and plant.road_holds == 0
        assert len(unread) >= params.sim.steps - 1
        settled = unread[len(unread) // 5 :]
        assert max(settled) <= SHARED_WAKE_ROWS + ROAD_TAKE_PER_STEP, (max(unread), max(settled))


def test_sharing_a_loop_the_road_sends_its_preload_in_chunks_the_plant_takes_in_between() -> None:
    """Lockstep, a run longer than the preload: the road sends the preload a chunk per wake and the plant's
    turns take each one, so no reader holds thousands of unread rows; the plant starts with all of it."""
    from halfcar_ros.nodes.road_profile import PRELOAD_CHUNK
    from halfcar_ros.topics import ROAD_PRELOAD_ROWS

    with four_nodes(146, 10.0) as (composed, nodes, _params):
        road, plant = nodes[0], nodes[-1]
        unread: list[int] = []  # rows published and not in the plant's hand, before each of the road's wakes
        real_wake = road.on_wake

        def traced() -> None:
            unread.append(road.next_k - plant.runner.k - len(plant.road_rows))
            real_wake()

        road.on_wake = traced
        assert composed.spin_until(lambda: plant.gate.started, 60.0)
        assert plant.gate.preload_last == ROAD_PRELOAD_ROWS - 1
        assert max(plant.road_rows) >= plant.gate.preload_last  # it started with the whole preload in hand
        assert max(unread) <= PRELOAD_CHUNK, max(unread)
