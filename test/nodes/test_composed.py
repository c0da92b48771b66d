"""Composed turns: the nodes the loop waited on go first, the timed ones after.

The rig's three real nodes composed as ``rig_container`` composes them (road, power monitor, plant
in that order of creation), a scripted controller in the same process answering over DDS: in every
turn in which the loop waited on the plant's command, the plant took its turn before the road and
the power monitor, so their work never delays the plant's answer to a command.
"""

from __future__ import annotations

import os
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
