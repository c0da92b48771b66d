"""lockstep sim time: controller and power_monitor follow the ``t`` of ``/halfcar/state`` without a ``/clock``
subscription; road_profile follows ``/clock`` and subscribes no state.

The controller's and the power monitor's ROS clock must read t_k (the value the plant's
``/clock`` carries at step k) after state k, without a ``/clock`` subscription (one executor
wake-up less per node and step); road_profile's must read the newest ``/clock``, and it must not
subscribe ``/halfcar/state`` (its pacing needs no per-step message).  ``use_sim_time`` is true for
all three.  One Context, discovery OFF, domain 64.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from halfcar_ros.core.params import load_params  # noqa: E402
from halfcar_ros.core.simulation import simulate  # noqa: E402
from halfcar_ros.nodes.parameters import flat_overrides  # noqa: E402
from halfcar_ros.nodes.qos import qos_for  # noqa: E402
from halfcar_ros.nodes.runner import make_executor, spin_some  # noqa: E402
from halfcar_ros.topics import STATE  # noqa: E402

CONFIG = str(Path(__file__).resolve().parents[2] / "config" / "halfcar.yaml")


def test_lockstep_nodes_clock_follows_state_time_without_clock_subscription() -> None:
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64MultiArray

    from halfcar_ros.nodes.controller import ControllerNode
    from halfcar_ros.nodes.power_monitor import PowerMonitorNode
    from halfcar_ros.nodes.road_profile import RoadProfileNode
    from halfcar_ros.topics import CLOCK_TOPIC, encode_clock

    overrides = {"sim.mode": "lockstep", "sim.duration": 0.005, "controller.algorithm": "composite"}
    reference = simulate(load_params(CONFIG, overrides=overrides))
    states = reference.topics[STATE.name]
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "OFF"
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=64)
    executor = make_executor(context)
    nodes = []
    try:
        for cls in (RoadProfileNode, ControllerNode, PowerMonitorNode):
            node = cls(context=context, params_source=CONFIG, parameter_overrides=flat_overrides(overrides))
            nodes.append(node)
            executor.add_node(node)
        player = rclpy.create_node("state_player", context=context)
        nodes.append(player)
        executor.add_node(player)
        pub = player.create_publisher(Float64MultiArray, STATE.name, qos_for("lockstep"))
        clock_pub = player.create_publisher(Clock, CLOCK_TOPIC, qos_for("lockstep"))
        deadline = time.monotonic() + 10.0
        while pub.get_subscription_count() < 2 or clock_pub.get_subscription_count() < 1:
            assert time.monotonic() < deadline, "the nodes did not subscribe"
            spin_some(executor, 0.01)
        road, followers = nodes[0], nodes[1:3]
        for node in nodes[:3]:
            assert node.get_parameter("use_sim_time").value is True
            subscribed: set[str] = set()
            for owner in (node.get_name(), f"{node.get_name()}_poll"):  # + its polled subscriptions, if any
                if owner in node.get_node_names():
                    subscribed |= {name for name, _ in node.get_subscriber_names_and_types_by_node(owner, "/")}
            if node is road:
                assert subscribed == {CLOCK_TOPIC}, subscribed
            else:
                assert CLOCK_TOPIC not in subscribed, node.get_name()
                assert STATE.name in subscribed
            assert node.get_clock().ros_time_is_active
        for k in (0, 1, 2):
            pub.publish(STATE.encode(states[k]))
            deadline = time.monotonic() + 10.0
            while not all(node.get_clock().now().nanoseconds == round(states[k, 0] * 1e9) for node in followers):
                assert time.monotonic() < deadline, f"clocks did not reach t_{k}"
                spin_some(executor, 0.01)
        assert road.get_clock().now().nanoseconds == 0  # no /clock yet: the states do not move its clock
        clock_pub.publish(encode_clock(float(states[2, 0])))
        deadline = time.monotonic() + 10.0
        while road.get_clock().now().nanoseconds != round(states[2, 0] * 1e9):
            assert time.monotonic() < deadline, "road_profile's clock did not follow /clock"
            spin_some(executor, 0.01)
        assert states[2, 0] == pytest.approx(2 * reference.params.sim.dt)
        assert np.isfinite(states[:3]).all()
    finally:
        executor.shutdown()
        for node in reversed(nodes):
            node.destroy_node()
        rclpy.shutdown(context=context)
