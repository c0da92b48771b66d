"""The graph's QoS helpers: a sparse topic's depth spans the time a per-step topic's does."""

from __future__ import annotations

from pathlib import Path

import pytest
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

from halfcar_ros.nodes.qos import (
    LATEST_ONLY_DEPTH,
    LOCKSTEP_DEPTH,
    REALTIME_DEPTH,
    every_nth_depth,
    qos_for,
    with_depth,
)

CONFIG = Path(__file__).resolve().parents[2] / "config" / "halfcar.yaml"


def test_a_topic_every_nth_step_keeps_the_same_span_of_steps() -> None:
    assert every_nth_depth(REALTIME_DEPTH, 25) == 1200 and REALTIME_DEPTH == 30000
    assert every_nth_depth(10000, 3) == 3334  # rounded up: never less than the span
    assert every_nth_depth(30000, 1) == 30000
    assert every_nth_depth(100, 25) == LATEST_ONLY_DEPTH  # never shallower than a newest-only reader


def test_with_depth_keeps_every_other_policy() -> None:
    qos = with_depth(qos_for("realtime"), 1200)
    assert qos.depth == 1200
    assert qos.reliability == ReliabilityPolicy.RELIABLE and qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert qos.history == qos_for("realtime").history


@pytest.mark.parametrize(("mode", "depth"), [("lockstep", LOCKSTEP_DEPTH), ("realtime", REALTIME_DEPTH)])
def test_the_plant_keeps_as_many_steps_of_clock_as_of_states(mode: str, depth: int) -> None:
    import rclpy

    from halfcar_ros.nodes.inprocess import local_context
    from halfcar_ros.nodes.plant_simulator import PlantSimulatorNode

    context = local_context(["--ros-args", "-p", f"sim.mode:={mode}"], 191)
    try:
        plant = PlantSimulatorNode(context=context, params_source=str(CONFIG))
        try:
            every = int(plant.local_params["clock_publish_every"])
            assert plant.clock_pub.publisher.qos_profile.depth == every_nth_depth(depth, every) == depth // 25
            assert plant.qos.depth == depth  # the state's writer keeps the mode's depth
        finally:
            plant.destroy_node()
    finally:
        rclpy.shutdown(context=context)
