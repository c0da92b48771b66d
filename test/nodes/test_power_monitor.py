"""power_monitor: its /halfcar/state reader comes after the controller's (a writer delivers in matching order)."""

from __future__ import annotations

import time

import pytest

rclpy = pytest.importorskip("rclpy")

from halfcar_ros.nodes.parameters import flat_overrides  # noqa: E402
from halfcar_ros.nodes.qos import qos_for  # noqa: E402
from halfcar_ros.nodes.reader_order import READER_ORDER_MARGIN_S, ReaderOrderGate  # noqa: E402
from halfcar_ros.nodes.runner import make_executor, spin_until  # noqa: E402
from halfcar_ros.topics import STATE  # noqa: E402


def _state_readers(node) -> dict[str, float]:
    return {info.node_name: time.monotonic() for info in node.get_subscriptions_info_by_topic(STATE.name)}


@pytest.fixture
def context(monkeypatch):
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "OFF")
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=39)
    yield ctx
    rclpy.shutdown(context=ctx)


def test_reader_order_gate_waits_for_the_writer_and_the_first_readers_then_the_margin(context) -> None:
    from std_msgs.msg import Float64MultiArray

    watcher = rclpy.create_node("watcher", context=context)
    others = []
    executor = make_executor(context)
    try:
        executor.add_node(watcher)
        gate = ReaderOrderGate(watcher, "/t_order", ("first_reader",), margin_s=0.2, timeout_s=30.0)
        assert not spin_until(executor, gate.ready, 0.3)
        assert gate.missing() == ["a writer", "first_reader"]
        writer = rclpy.create_node("writer", context=context)
        others.append(writer)
        writer.create_publisher(Float64MultiArray, "/t_order", qos_for("lockstep"))
        assert spin_until(executor, lambda: gate.missing() == ["first_reader"], 10.0)
        assert not gate.ready()
        reader = rclpy.create_node("first_reader_poll", context=context)  # a _poll helper counts as its node
        others.append(reader)
        reader.create_subscription(Float64MultiArray, "/t_order", lambda _m: None, qos_for("lockstep"), raw=True)
        assert spin_until(executor, lambda: gate.missing() == [], 10.0)
        seen = time.monotonic()
        assert spin_until(executor, gate.ready, 10.0)
        assert time.monotonic() - seen >= 0.2 - 0.03  # the margin (the gate looks every 20 ms)
        assert not gate.timed_out
        lonely = ReaderOrderGate(watcher, "/t_order", ("nobody",), margin_s=0.0, timeout_s=0.3)
        started = time.monotonic()
        assert spin_until(executor, lonely.ready, 10.0)
        assert lonely.timed_out and time.monotonic() - started >= 0.3
        assert "nobody" in lonely.waited_text() and "anyway" in lonely.waited_text()
    finally:
        executor.shutdown()
        for node in (*others, watcher):
            node.destroy_node()


def test_power_monitor_subscribes_the_states_only_after_the_controller(context) -> None:
    """No /halfcar/state reader of the power monitor (so a waiting plant would not start) until the
    plant's writer and the controller's reader are there; then it subscribes after the margin."""
    from std_msgs.msg import Float64MultiArray

    from halfcar_ros.nodes.power_monitor import PowerMonitorNode

    monitor = PowerMonitorNode(context=context, parameter_overrides=flat_overrides({"sim.mode": "lockstep"}))
    plant = rclpy.create_node("plant_simulator", context=context)
    controller = None
    executor = make_executor(context)
    try:
        executor.add_node(monitor)
        executor.add_node(plant)
        state_pub = plant.create_publisher(Float64MultiArray, STATE.name, qos_for("lockstep"))
        assert not spin_until(executor, lambda: state_pub.get_subscription_count() > 0, 1.5)
        assert monitor.sub is None
        controller = rclpy.create_node("controller", context=context)
        controller.create_subscription(Float64MultiArray, STATE.name, lambda _m: None, qos_for("lockstep"), raw=True)
        assert spin_until(executor, lambda: state_pub.get_subscription_count() == 1, 10.0)
        matched_controller = time.monotonic()
        assert spin_until(executor, lambda: state_pub.get_subscription_count() == 2, 10.0)
        assert time.monotonic() - matched_controller >= READER_ORDER_MARGIN_S - 0.05
        names = sorted(_state_readers(plant))
        assert names == ["controller", "power_monitor_poll"], names
    finally:
        executor.shutdown()
        for node in (controller, plant, monitor):
            if node is not None:
                node.destroy_node()
