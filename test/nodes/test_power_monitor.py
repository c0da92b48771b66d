"""power_monitor: its /halfcar/state reader comes after the controller's (a writer delivers in matching order);
it ends with one error line when the plant's writer has gone with states missing, and not when every state
was delivered; a node whose readers did not acknowledge its last messages says so."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.duration import Duration  # noqa: E402

from halfcar_ros.core.params import load_params  # noqa: E402
from halfcar_ros.core.simulation import simulate  # noqa: E402
from halfcar_ros.nodes.composed import Composed  # noqa: E402
from halfcar_ros.nodes.parameters import flat_overrides  # noqa: E402
from halfcar_ros.nodes.qos import qos_for  # noqa: E402
from halfcar_ros.nodes.reader_order import READER_ORDER_MARGIN_S, ReaderOrderGate  # noqa: E402
from halfcar_ros.nodes.runner import make_executor, spin_until  # noqa: E402
from halfcar_ros.topics import POWER, STATE  # noqa: E402

CONFIG = str(Path(__file__).resolve().parents[2] / "config" / "halfcar.yaml")
#: 20 steps of the passive car, lockstep
SHORT = {"sim.mode": "lockstep", "sim.duration": 0.02, "controller.algorithm": "passive"}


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


def _monitor_with_a_plant(context, states_sent: int, *, wait_taken: bool) -> tuple[object, float]:
    """A power monitor, a stand-in plant publishing the offline run's states 0..states_sent-1 once the
    monitor's reader has matched, then (acknowledged, as the plant's end waits for) destroying its writer.
    The monitor and the seconds from the writer's going to the monitor's end."""
    from std_msgs.msg import Float64MultiArray

    from halfcar_ros.nodes.power_monitor import PowerMonitorNode

    states = simulate(load_params(CONFIG, overrides=SHORT)).topics[STATE.name]
    monitor = PowerMonitorNode(context=context, params_source=CONFIG, parameter_overrides=flat_overrides(SHORT))
    plant = rclpy.create_node("plant_simulator", context=context)
    controller = rclpy.create_node("controller", context=context)
    executor = make_executor(context)
    composed = Composed(context, executor, [monitor])
    try:
        for node in (monitor, plant, controller):
            executor.add_node(node)
        controller.create_subscription(Float64MultiArray, STATE.name, lambda _m: None, qos_for("lockstep"), raw=True)
        state_pub = plant.create_publisher(Float64MultiArray, STATE.name, qos_for("lockstep"))
        assert composed.spin_until(lambda: state_pub.get_subscription_count() == 2, 20.0)
        for k in range(states_sent):
            state_pub.publish(STATE.encode(states[k]))
        if wait_taken:
            assert composed.spin_until(lambda: monitor.steps_done == states_sent - 1, 10.0)
        assert state_pub.wait_for_all_acked(Duration(seconds=5.0))
        plant.destroy_publisher(state_pub)
        gone = time.monotonic()
        assert composed.spin_until(lambda: monitor.done, 10.0)
        return monitor, time.monotonic() - gone
    finally:
        executor.shutdown()
        for node in (controller, plant, monitor):
            node.destroy_node()


def test_power_monitor_fails_at_once_naming_the_states_when_the_plants_writer_has_gone(context) -> None:
    """States 0..4 of 20 delivered, then the plant's writer gone: nothing can send 5..20, so the
    monitor ends (exit code 1) with one line naming them, instead of waiting for them for ever."""
    monitor, took_s = _monitor_with_a_plant(context, 5, wait_taken=True)
    assert monitor.exit_code == 1
    assert monitor.steps_done == 4
    assert monitor.error == (
        f"{STATE.name}: the plant's writer has gone after state 4; states 5..20 never arrived, and the energy "
        "integrals would stop short"
    )
    assert took_s < 10.0  # at once (a writer check every 0.1 s), not at some later timeout


def test_power_monitor_takes_every_delivered_state_after_the_writer_has_gone(context) -> None:
    """Every state 0..20 delivered (acknowledged) but none taken yet when the writer goes: the monitor
    takes them all and ends as after any complete run (exit code 0, energy to the last step)."""
    monitor, _took_s = _monitor_with_a_plant(context, 21, wait_taken=False)
    assert monitor.error is None and monitor.exit_code == 0
    assert monitor.steps_done == 20
    assert monitor.summary()["e_consumed_J"] >= 0.0


READER = """
import sys, rclpy
from std_msgs.msg import Float64MultiArray
from halfcar_ros.nodes.qos import qos_for
rclpy.init(domain_id=int(sys.argv[1]))
node = rclpy.create_node("stalled_reader")
sub = node.create_subscription(Float64MultiArray, sys.argv[2], lambda _m: None, qos_for("lockstep"), raw=True)
print("ready", flush=True)
rclpy.spin(node)
"""


def test_a_reader_that_does_not_acknowledge_the_last_messages_is_named_at_the_end(monkeypatch) -> None:
    """A reader in another process stopped (SIGSTOP: a reader starved of the CPU) while matched: the
    node's end waits its timeout, then names the topic in one warning and ``unacknowledged``."""
    from halfcar_ros.nodes.power_monitor import PowerMonitorNode

    domain = 170
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain)}
    reader = subprocess.Popen(
        [sys.executable, "-c", READER, str(domain), POWER.name], stdout=subprocess.PIPE, text=True, env=env
    )
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    monitor = PowerMonitorNode(context=ctx, parameter_overrides=flat_overrides(SHORT))
    executor = make_executor(ctx)
    try:
        executor.add_node(monitor)
        assert reader.stdout is not None and reader.stdout.readline().strip() == "ready"
        assert spin_until(executor, lambda: monitor.pub.publisher.get_subscription_count() == 1, 30.0)
        monitor.final_flush(1.0)  # matched, nothing sent: nothing to acknowledge
        assert "unacknowledged" not in monitor.extra
        os.kill(reader.pid, signal.SIGSTOP)
        for k in range(5):
            monitor.pub.publish_values([0.0, float(k)] + [0.0] * (POWER.size - 2))
        monitor.final_flush(1.0)
        assert monitor.extra["unacknowledged"] == [POWER.name]
        assert 1.0 <= monitor.extra["ack_wait_s"] < 5.0
        os.kill(reader.pid, signal.SIGCONT)
        assert monitor.flush(10.0) == []  # running again, the reader acknowledges
    finally:
        reader.kill()
        reader.wait()
        executor.shutdown()
        monitor.destroy_node()
        rclpy.shutdown(context=ctx)
