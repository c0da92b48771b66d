"""Live parameters of the controller node, through its real rclpy parameter services (as ``ros2 param set`` calls them).

In one process: a ControllerNode and a client node calling its ``SetParameters`` service with
rclpy's ``AsyncParameterClient``; the status events are read back from ``/halfcar/status``.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from typing import Any

import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.parameter import Parameter  # noqa: E402
from rclpy.parameter_client import AsyncParameterClient  # noqa: E402

from halfcar_ros.nodes.live_params import LOCKSTEP_REASON  # noqa: E402
from halfcar_ros.nodes.parameters import flat_overrides  # noqa: E402
from halfcar_ros.nodes.reports import PARAMETER_CHANGED  # noqa: E402
from halfcar_ros.nodes.runner import make_executor, spin_until  # noqa: E402
from halfcar_ros.topics import STATE, STATUS_TOPIC  # noqa: E402


@pytest.fixture
def context(monkeypatch: pytest.MonkeyPatch) -> Iterator[Any]:
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "OFF")
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=164)
    yield ctx
    rclpy.shutdown(context=ctx)


class Rig:
    """A controller node in ``mode``, a client of its parameter services, and the status events it published."""

    def __init__(self, context: Any, mode: str) -> None:
        from std_msgs.msg import String

        from halfcar_ros.nodes.controller import ControllerNode

        overrides = {"sim.mode": mode, "controller.algorithm": "composite"}
        self.controller = ControllerNode(context=context, parameter_overrides=flat_overrides(overrides))
        self.client_node = rclpy.create_node("param_setter", context=context)
        self.events: list[dict[str, Any]] = []
        self.client_node.create_subscription(
            String, STATUS_TOPIC, lambda m: self.events.append(json.loads(m.data)), 100
        )
        self.client = AsyncParameterClient(self.client_node, "controller")
        self.executor = make_executor(context)
        self.executor.add_node(self.controller)
        self.executor.add_node(self.client_node)
        assert spin_until(self.executor, self.client.services_are_ready, 20.0)

    def set(self, name: str, value: object) -> Any:
        future = self.client.set_parameters([Parameter(name, value=value)])
        assert spin_until(self.executor, future.done, 20.0)
        (result,) = future.result().results
        return result

    def get(self, name: str) -> Any:
        future = self.client.get_parameters([name])
        assert spin_until(self.executor, future.done, 20.0)
        return future.result().values[0].double_value

    def close(self) -> None:
        self.executor.shutdown()
        self.client_node.destroy_node()
        self.controller.destroy_node()


def _state(t: float, k: int) -> tuple[float, ...]:
    row = [0.0] * STATE.size
    row[0], row[1] = t, float(k)
    row[STATE.index("z_c")] = 0.01
    return tuple(row)


def test_lockstep_refuses_every_change_with_the_reason(context: Any) -> None:
    rig = Rig(context, "lockstep")
    try:
        for name, value in (("controller.k_1", 12.0), ("controller.T_r", 1.0)):
            result = rig.set(name, value)
            assert not result.successful and result.reason == LOCKSTEP_REASON
        assert rig.get("controller.k_1") == 10.0
        assert rig.controller.params.controller.k_1 == 10.0 and rig.controller.live.pending is None
        # one name per setting: the law is controller.algorithm only
        assert rig.controller.has_parameter("controller.algorithm") and not rig.controller.has_parameter("algorithm")
    finally:
        rig.close()


def test_a_rejected_change_leaves_the_controller_untouched_and_says_why(context: Any) -> None:
    rig = Rig(context, "realtime")
    try:
        gains = rig.controller.controller._gains
        for name, value, allowed in (
            ("controller.k_1", -1.0, "allowed: a floating-point number > 0"),
            ("controller.T_r", 0.0, "allowed: a floating-point number > 0"),
            ("controller.forgetting", float("nan"), "allowed: a finite number"),
        ):
            result = rig.set(name, value)
            assert not result.successful
            assert f"parameter '{name}'" in result.reason and allowed in result.reason, result.reason
        fixed = rig.set("vehicle.M", 1200.0)  # not a live parameter: read-only, rclpy's own refusal
        assert not fixed.successful and "read-only" in fixed.reason
        rig.controller.process(_state(0.5, 500))
        assert rig.controller.controller._gains == gains
        assert rig.controller.params.controller.k_1 == 10.0 and rig.controller.live.pending is None
        assert rig.get("controller.k_1") == 10.0
        spin_until(rig.executor, lambda: False, 0.3)
        assert not [e for e in rig.events if e.get("event") == PARAMETER_CHANGED]
    finally:
        rig.close()


def test_an_accepted_change_is_taken_at_the_next_step_and_published_once(context: Any) -> None:
    rig = Rig(context, "realtime")
    try:
        result = rig.set("controller.k_1", 12.0)
        assert result.successful, result.reason
        assert rig.get("controller.k_1") == 12.0
        assert rig.controller.controller.k_1 == 10.0  # not before the next step
        rig.controller.process(_state(2.0, 2000))
        assert rig.controller.controller.k_1 == 12.0 and rig.controller.params.controller.k_1 == 12.0
        assert spin_until(rig.executor, lambda: any(e.get("event") == PARAMETER_CHANGED for e in rig.events), 10.0)
        (event,) = [e for e in rig.events if e.get("event") == PARAMETER_CHANGED]
        assert event == {"node": "controller", "event": PARAMETER_CHANGED, "name": "controller.k_1", "old": 10.0,
                         "new": 12.0, "t": 2.0, "k": 2000}  # fmt: skip
        rig.controller.process(_state(2.001, 2001))
        assert len(rig.controller.live.applied) == 1
        assert rig.controller.summary()["parameter_changes"] == [
            {"name": "controller.k_1", "old": 10.0, "new": 12.0, "t": 2.0, "k": 2000}
        ]
    finally:
        rig.close()
