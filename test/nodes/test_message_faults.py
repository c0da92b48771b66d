"""Bad messages (in one process): rejected, counted by reason, reported on /halfcar/status and in
the shutdown summary; the plant never integrates a non-finite (or otherwise rejected) command.

* plant_simulator, realtime, driven tick by tick (``tick()`` called by the test, so the run is
  deterministic): a test node publishes the road rows and answers each state with a command; at
  chosen steps it adds a NaN command, an inf command, a wrong length, a wrong layout label, a
  message without a layout (no ``dim``), a malformed (truncated) message, a repeated and an
  out-of-order step index; and among the road rows a NaN row and a repeated row.  Every bad
  message carries the distinctive force 2999 N: that force must never appear in the applied
  ``u_f, u_r`` of any state, and every state field stays finite.
* controller + power_monitor, lockstep: the test node plays the offline run's states 0..3 with the
  same kinds of fault in between; the controller answers exactly states 0..3 with the offline run's
  commands, both nodes count the same rejections.

One Context per test, discovery OFF, domains 112 and 113.
"""

from __future__ import annotations

import json
import os
import struct
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from halfcar_ros.core.params import load_params  # noqa: E402
from halfcar_ros.core.roads import make_road  # noqa: E402
from halfcar_ros.core.simulation import simulate  # noqa: E402
from halfcar_ros.nodes.base import HalfcarNode  # noqa: E402
from halfcar_ros.nodes.composed import Composed  # noqa: E402
from halfcar_ros.nodes.parameters import flat_overrides  # noqa: E402
from halfcar_ros.nodes.qos import qos_for  # noqa: E402
from halfcar_ros.nodes.runner import make_executor  # noqa: E402
from halfcar_ros.topics import (  # noqa: E402
    COMMAND,
    ROAD,
    STATE,
    STATUS_TOPIC,
    TopicLayout,
    _cdr_prefix,
)

CONFIG = str(Path(__file__).resolve().parents[2] / "config" / "halfcar.yaml")
BAD_FORCE = 2999.0


def _wrong_length(layout: TopicLayout, values: list[float]) -> bytes:
    return _cdr_prefix(layout.label, len(values))[0] + struct.pack(f"<{len(values)}d", *values)


def _wrong_label(layout: TopicLayout, row: np.ndarray) -> bytes:
    """The same number of values under another label (the fields renamed)."""
    return _cdr_prefix(layout.label.replace(",", ";"), layout.size)[0] + np.asarray(row, dtype="<f8").tobytes()


def _no_layout(row: np.ndarray) -> Any:
    from std_msgs.msg import Float64MultiArray

    msg = Float64MultiArray()
    msg.data = [float(v) for v in row]
    return msg  # layout.dim is empty: no label at all


class Harness:
    """One Context, the nodes under test, a test node (publishers + /halfcar/status listener)."""

    def __init__(self, domain: int, mode: str) -> None:
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "OFF"
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.nodes: list[Any] = []
        self.executor = make_executor(self.context)
        self.composed = Composed(self.context, self.executor, [])
        self.test = rclpy.create_node("fault_injector", context=self.context)
        self.add(self.test)
        self.qos = qos_for(mode)
        self.status: list[dict[str, Any]] = []
        self.received: dict[str, list[np.ndarray]] = {}
        from std_msgs.msg import String

        self.test.create_subscription(String, STATUS_TOPIC, lambda m: self.status.append(json.loads(m.data)), 100)

    def add(self, node: Any) -> Any:
        self.nodes.append(node)
        self.executor.add_node(node)
        if isinstance(node, HalfcarNode):
            self.composed.nodes.append(node)
        return node

    def publisher(self, topic: str) -> Any:
        from std_msgs.msg import Float64MultiArray

        return self.test.create_publisher(Float64MultiArray, topic, self.qos)

    def listen(self, layout: TopicLayout) -> list[np.ndarray]:
        from std_msgs.msg import Float64MultiArray

        rows: list[np.ndarray] = []
        self.received[layout.name] = rows
        self.test.create_subscription(
            Float64MultiArray, layout.name, lambda m: rows.append(np.array(m.data, dtype=np.float64)), self.qos
        )
        return rows

    def spin_until(self, condition: Callable[[], bool], timeout_s: float = 10.0) -> None:
        assert self.composed.spin_until(condition, timeout_s), "timed out waiting for the graph"

    def step(self) -> None:
        self.composed.step(timeout_s=0.005, service_every_s=0.0)

    def close(self) -> None:
        self.executor.shutdown()
        for node in reversed(self.nodes):
            node.destroy_node()
        rclpy.shutdown(context=self.context)


def _rejections(status: list[dict[str, Any]], node: str) -> dict[str, int]:
    """The highest count reported per reason by ``node``'s 'rejected' status events."""
    out: dict[str, int] = {}
    for event in status:
        if event.get("node") == node and event.get("event") == "rejected":
            out[event["reason"]] = max(out.get(event["reason"], 0), int(event["count"]))
    return out


def test_realtime_plant_rejects_bad_commands_and_road_rows_and_never_integrates_them() -> None:
    from halfcar_ros.nodes.plant_simulator import PlantSimulatorNode

    overrides = {"sim.mode": "realtime", "sim.duration": 0.06, "controller.algorithm": "passive"}
    params = load_params(CONFIG, overrides=overrides)
    n = params.sim.steps
    h = Harness(112, "realtime")
    try:
        plant = h.add(
            PlantSimulatorNode(
                context=h.context,
                params_source=CONFIG,
                parameter_overrides=flat_overrides({**overrides, "wait_for_subscribers": 1}),
            )
        )
        road_pub = h.publisher(ROAD.name)
        cmd_pub = h.publisher(COMMAND.name)
        states = h.listen(STATE)
        h.spin_until(
            lambda: (
                road_pub.get_subscription_count() >= 1
                and cmd_pub.get_subscription_count() >= 1
                and plant.state_pub.publisher.get_subscription_count() >= 1
                and plant._status.get_subscription_count() >= 1
            )
        )
        road_rows = make_road(params).rows(n + 1, params.sim.dt)
        sent = 0
        for k, row in enumerate(road_rows):
            if k == 30:
                bad = row.copy()
                bad[2] = np.nan
                road_pub.publish(ROAD.encode(bad))
                sent += 1
            road_pub.publish(ROAD.encode(row))
            sent += 1
            if k == 20:
                road_pub.publish(ROAD.encode(row))  # repeated
                sent += 1
        # the plant polls its road rows (it takes them at each tick), so take them here as a tick would
        h.spin_until(lambda: plant.road_sub.poll() >= 0 and plant.counters.msgs_in >= sent)

        good_u: set[tuple[float, float]] = {(0.0, 0.0)}
        assert not plant.tick() and plant.gate.started and not states  # the start: state 0 comes in the next tick
        for k in range(n + 1):
            assert plant.tick()
            h.spin_until(lambda k=k: len(states) >= k + 1)
            if k == n:
                break
            t = k * params.sim.dt
            u = (10.0 * (k + 1), -5.0 * (k + 1))
            good_u.add(u)
            blobs: list[Any] = []
            bad_row = np.array([t, float(k), BAD_FORCE, BAD_FORCE])
            if k == 10:
                blobs += [
                    COMMAND.encode(np.array([t, float(k), np.nan, BAD_FORCE])),
                    COMMAND.encode(np.array([t, float(k), BAD_FORCE, np.inf])),
                    _wrong_length(COMMAND, [t, float(k), BAD_FORCE, BAD_FORCE, 0.0]),
                    _wrong_label(COMMAND, bad_row),
                    _no_layout(bad_row),
                    COMMAND.encode(bad_row)[:-5],  # truncated
                ]
            blobs.append(COMMAND.encode(np.array([t, float(k), *u])))
            if k == 12:
                blobs.append(COMMAND.encode(bad_row))  # step 12 again: repeated
            if k == 14:
                blobs.append(COMMAND.encode(np.array([t - 0.002, k - 2.0, BAD_FORCE, BAD_FORCE])))  # out of order
            for blob in blobs:
                cmd_pub.publish(blob)
            sent += len(blobs)
            # the plant takes its commands at each tick: take them here as its next tick would
            h.spin_until(lambda sent=sent: plant.command_sub.poll() >= 0 and plant.counters.msgs_in >= sent)
        assert plant.done
        h.spin_until(lambda: len(h.status) >= 9 and any(e["event"] == "rejected" for e in h.status), 5.0)
        for _ in range(20):
            h.step()
        summary = plant.summary()
        text = plant.summary_text()
    finally:
        h.close()
    expected = {
        "non_finite": 3,
        "wrong_length": 1,
        "wrong_label": 2,
        "malformed": 1,
        "repeated": 2,
        "out_of_order": 1,
    }
    assert summary["rejected_by_reason"] == expected
    assert summary["rejected"] == 10 and "rejected 10" in text
    assert summary["steps_done"] == n
    assert _rejections(h.status, "plant_simulator") == expected  # every kind reported on the status topic
    got = np.array(states)
    assert got.shape == (n + 1, STATE.size)
    assert np.isfinite(got).all()
    np.testing.assert_array_equal(got[:, 1], np.arange(n + 1))
    u_f, u_r = got[:, STATE.index("u_f")], got[:, STATE.index("u_r")]
    assert BAD_FORCE not in u_f and BAD_FORCE not in u_r
    assert {(float(a), float(b)) for a, b in zip(u_f, u_r, strict=True)} <= good_u
    # the road was never held: the NaN row was replaced by the good one that followed it
    assert summary["road_holds"] == 0
    assert summary["fallback_steps"] == 0


def test_lockstep_controller_and_power_monitor_reject_bad_states() -> None:
    from halfcar_ros.nodes.controller import ControllerNode
    from halfcar_ros.nodes.power_monitor import PowerMonitorNode

    overrides = {"sim.mode": "lockstep", "sim.duration": 0.01, "controller.algorithm": "composite"}
    params = load_params(CONFIG, overrides=overrides)
    reference = simulate(params).topics
    ref_states, ref_commands = reference[STATE.name], reference[COMMAND.name]
    h = Harness(113, "lockstep")
    try:
        ctrl = h.add(
            ControllerNode(context=h.context, params_source=CONFIG, parameter_overrides=flat_overrides(overrides))
        )
        power = h.add(
            PowerMonitorNode(context=h.context, params_source=CONFIG, parameter_overrides=flat_overrides(overrides))
        )
        state_pub = h.publisher(STATE.name)
        commands = h.listen(COMMAND)
        h.spin_until(
            lambda: (
                state_pub.get_subscription_count() >= 2
                and ctrl._status.get_subscription_count() >= 1
                and power._status.get_subscription_count() >= 1
                and ctrl.cmd_pub.publisher.get_subscription_count() >= 1
            )
        )
        s = ref_states
        nan_state = s[1].copy()
        nan_state[STATE.index("phi_dot")] = np.nan
        inf_state = s[1].copy()
        inf_state[STATE.index("z_rf")] = -np.inf
        sequence: list[Any] = [
            STATE.encode(s[0]),
            STATE.encode(nan_state),
            STATE.encode(inf_state),
            _wrong_length(STATE, list(s[1][:-1])),
            _wrong_label(STATE, s[1]),
            _no_layout(s[1]),
            STATE.encode(s[0]),  # repeated
            STATE.encode(s[2]),  # out of order (lockstep: 1 must come first)
            STATE.encode(s[1]),
            STATE.encode(s[2]),
            STATE.encode(s[3]),
        ]
        for blob in sequence:
            state_pub.publish(blob)
        h.spin_until(lambda: len(commands) >= 4 and ctrl.counters.msgs_in >= len(sequence))
        h.spin_until(lambda: power.counters.msgs_in >= len(sequence))
        h.spin_until(
            lambda: len(_rejections(h.status, "controller")) >= 5 and len(_rejections(h.status, "power_monitor")) >= 5
        )
        for _ in range(20):
            h.step()
        ctrl_summary, power_summary = ctrl.summary(), power.summary()
    finally:
        h.close()
    expected = {"non_finite": 2, "wrong_length": 1, "wrong_label": 2, "repeated": 1, "out_of_order": 1}
    assert ctrl_summary["rejected_by_reason"] == expected
    assert power_summary["rejected_by_reason"] == expected
    assert _rejections(h.status, "controller") == expected
    assert _rejections(h.status, "power_monitor") == expected
    assert ctrl_summary["steps_done"] == 4
    got = np.array(commands)
    assert got.shape == (4, COMMAND.size)
    np.testing.assert_allclose(got, ref_commands[:4], rtol=0.0, atol=1e-9)


def test_lockstep_power_monitor_fails_loudly_when_states_are_lost() -> None:
    """States 3..5 never arrive (as if it fell further behind than the QoS history): exit code 1 and
    one error naming them, instead of energy integrals that skip three steps; a single stray state
    ahead (rejected as out of order, the sequence goes on) is not a loss."""
    from halfcar_ros.nodes.power_monitor import PowerMonitorNode

    overrides = {"sim.mode": "lockstep", "sim.duration": 0.02, "controller.algorithm": "passive"}
    states = simulate(load_params(CONFIG, overrides=overrides)).topics[STATE.name]
    h = Harness(114, "lockstep")
    try:
        power = h.add(
            PowerMonitorNode(context=h.context, params_source=CONFIG, parameter_overrides=flat_overrides(overrides))
        )
        state_pub = h.publisher(STATE.name)
        h.spin_until(lambda: state_pub.get_subscription_count() >= 1 and power._status.get_subscription_count() >= 1)
        for k in (0, 1, 9, 2, 6, 7, 8):  # 9: a stray one; 6, 7: the states go on after 3..5 are missing
            state_pub.publish(STATE.encode(states[k]))
        h.spin_until(lambda: power.done)
        h.spin_until(lambda: any(e["event"] == "error" for e in h.status), 5.0)
    finally:
        h.close()
    assert power.exit_code == 1
    assert power.steps_done == 2
    assert power.counters.rejected["out_of_order"] == 2  # the stray 9 and the 6 that showed the gap
    assert power.error == (
        f"{STATE.name}: states 3..5 were lost (this node fell more than the QoS history behind the plant); "
        "the energy integrals would skip them"
    )
