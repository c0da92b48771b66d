"""Faults and bad messages (in one process): rejected, counted, never integrated; lockstep timeout.

A scripted controller (a plain rclpy node in the test) answers the plant with the core
controller's commands, plus bad messages on chosen steps: a NaN, a wrong length, a wrong layout
label, a repeated and an out-of-order step index.  The plant must reject and count each one and
the run must still equal the offline simulation; a controller that goes silent must end the
lockstep run with a clear error after ``sim.lockstep_timeout``.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from halfcar_ros.core.controllers import make_controller
from halfcar_ros.core.params import load_params
from halfcar_ros.core.simulation import simulate
from halfcar_ros.nodes.codec import decode_checked
from halfcar_ros.nodes.composed import Composed
from halfcar_ros.nodes.runner import make_executor
from halfcar_ros.topics import COMMAND, STATE, TopicLayout, _cdr_prefix

CONFIG = str(Path(__file__).resolve().parents[2] / "config" / "halfcar.yaml")
WRONG_LABEL = TopicLayout(COMMAND.name, ("t", "k", "u_front", "u_rear"), "a wrong label")


def _wrong_length(k: int) -> bytes:
    return _cdr_prefix(COMMAND.label, 5)[0] + struct.pack("<5d", k * 1e-3, float(k), 0.0, 0.0, 0.0)


class ScriptedController:
    """Answers /halfcar/state like the controller node, with faults injected at given steps."""

    def __init__(self, context: Any, params: Any, silent_from: int | None = None) -> None:
        import rclpy
        from std_msgs.msg import Float64MultiArray

        from halfcar_ros.nodes.qos import qos_for

        self.node = rclpy.create_node("controller", context=context)
        self.law = make_controller(params)
        self.silent_from = silent_from
        qos = qos_for("lockstep")
        self.pub = self.node.create_publisher(Float64MultiArray, COMMAND.name, qos)
        self.node.create_subscription(Float64MultiArray, STATE.name, self.on_state, qos, raw=True)
        self.n = params.sim.steps

    def on_state(self, blob: bytes) -> None:
        row = decode_checked(STATE, blob)
        k = int(row[1])
        if k >= self.n or (self.silent_from is not None and k >= self.silent_from):
            return
        u, _ = self.law.step(row)
        good = COMMAND.encode(np.array([row[0], k, u[0], u[1]]))
        publish = self.pub.publish
        if k == 5:
            publish(COMMAND.encode(np.array([row[0], k, np.nan, 0.0])))
            publish(_wrong_length(k))
            publish(WRONG_LABEL.encode(np.array([row[0], k, u[0], u[1]])))
        if k == 7:
            publish(COMMAND.encode(np.array([row[0], k + 2, u[0], u[1]])))
        publish(good)
        if k == 6:
            publish(good)


def _run(overrides: dict[str, object], domain: int, silent_from: int | None, timeout_s: float) -> tuple[Any, Any]:
    import rclpy

    from halfcar_ros.nodes.inprocess import Collector
    from halfcar_ros.nodes.plant_simulator import PlantSimulatorNode
    from halfcar_ros.nodes.power_monitor import PowerMonitorNode
    from halfcar_ros.nodes.road_profile import RoadProfileNode

    params = load_params(CONFIG, overrides=overrides)
    args = ["--ros-args", "--params-file", CONFIG]
    for name, value in overrides.items():
        args += ["-p", f"{name}:={value}"]
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "OFF"
    context = rclpy.Context()
    rclpy.init(args=args, context=context, domain_id=domain)
    road = RoadProfileNode(context=context, params_source=CONFIG)
    power = PowerMonitorNode(context=context, params_source=CONFIG)
    plant = PlantSimulatorNode(context=context, params_source=CONFIG)
    scripted = ScriptedController(context, params, silent_from)
    collector = Collector(context, "lockstep", [STATE.name])
    executor = make_executor(context)
    for node in (road, power, plant, scripted.node):
        executor.add_node(node)
    composed = Composed(context, executor, [road, power, plant])
    try:
        composed.spin_until(lambda: plant.done and collector.take() == 0, timeout_s)
        collector.take()
        return plant, collector.array(STATE.name)
    finally:
        executor.shutdown()
        for node in (road, power, plant, scripted.node, collector.node):
            node.destroy_node()
        rclpy.shutdown(context=context)


def test_bad_commands_are_rejected_counted_and_never_integrated() -> None:
    overrides: dict[str, object] = {"sim.duration": 0.5, "controller.algorithm": "composite"}
    plant, states = _run(overrides, domain=65, silent_from=None, timeout_s=60)
    assert plant.exit_code == 0, plant.error
    assert plant.counters.rejected == {
        "non_finite": 1,
        "wrong_length": 1,
        "wrong_label": 1,
        "repeated": 1,
        "out_of_order": 1,
    }
    summary = plant.summary()
    assert summary["rejected"] == 5 and summary["rejected_by_reason"]["non_finite"] == 1
    reference = simulate(load_params(CONFIG, overrides=overrides)).topics[STATE.name]
    assert states.shape == reference.shape
    assert np.isfinite(states).all()
    np.testing.assert_allclose(states, reference, rtol=0.0, atol=1e-9)


def test_silent_controller_ends_the_lockstep_run_after_the_timeout() -> None:
    # 3 s: longer than the host's stalls, so that only the silence can end the run
    overrides: dict[str, object] = {"sim.duration": 1.0, "sim.lockstep_timeout": 3.0}
    plant, states = _run(overrides, domain=66, silent_from=20, timeout_s=120)
    assert plant.exit_code == 1
    assert "lockstep timeout" in plant.error and "command for step 20" in plant.error, plant.error
    assert "sim.lockstep_timeout = 3 s" in plant.error
    assert states.shape[0] == 21  # states 0..20 were published, nothing after


@pytest.mark.parametrize(
    ("blob", "reason"),
    [
        (COMMAND.encode(np.array([0.0, 0.0, np.inf, 0.0])), "non_finite"),
        (_wrong_length(0), "wrong_length"),
        (WRONG_LABEL.encode(np.zeros(4)), "wrong_label"),
        (b"\x00\x01\x00\x00\xff", "malformed"),
    ],
)
def test_decode_checked_names_the_reason(blob: bytes, reason: str) -> None:
    from halfcar_ros.nodes.codec import MessageRejectedError

    with pytest.raises(MessageRejectedError) as info:
        decode_checked(COMMAND, blob)
    assert info.value.reason == reason
