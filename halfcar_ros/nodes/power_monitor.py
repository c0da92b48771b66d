"""power_monitor node: integrates actuator power and energy (MODEL.md section 7), ``/halfcar/power``.

``ros2 run halfcar_ros power_monitor --ros-args --params-file config/halfcar.yaml``

Subscribes ``/halfcar/state`` and answers every state row k with power row k
(:data:`halfcar_ros.topics.POWER`) from the core ``PowerMonitor`` (trapezoidal integration over
the state samples).  The node is event-driven in both modes: it is an observer whose integrals
need every state sample, and a timer would only add latency (in realtime its rate is the plant's).
It exits (code 0) after the final state (k = N).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import Any

from halfcar_ros.core.power import PowerMonitor
from halfcar_ros.nodes.common import make_node_class, run_node
from halfcar_ros.topics import POWER, STATE, FloatArray

HalfcarNode = make_node_class()


class PowerMonitorNode(HalfcarNode):  # type: ignore[misc, valid-type]
    """Answers each ``/halfcar/state`` row with a ``/halfcar/power`` row."""

    NODE_NAME = "power_monitor"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.monitor = PowerMonitor(self.params)
        self.pub = self.publisher(POWER.name)
        self.sub = self.subscribe(STATE, self.on_state)
        self.steps_done = -1
        self.last_row: FloatArray | None = None

    def on_state(self, row: FloatArray) -> None:
        k = self.accept_index(STATE, row)
        if k is None:
            return
        power = self.monitor.update(row)
        self.pub.publish_row(power)
        self.counters.msgs_out += 1
        self.steps_done = k
        self.last_row = power
        if k >= self.n_steps:
            self.finish()

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = super().summary()
        out["steps_done"] = self.steps_done
        if self.last_row is not None:
            out["e_act_J"] = float(self.last_row[POWER.index("e_act")])
            out["e_consumed_J"] = float(self.last_row[POWER.index("e_consumed")])
        return out

    def summary_keys(self) -> tuple[str, ...]:
        return ("e_act_J", "e_consumed_J")


def main(argv: Sequence[str] | None = None) -> None:
    sys.exit(run_node(PowerMonitorNode.NODE_NAME, PowerMonitorNode, argv, __doc__ or ""))


if __name__ == "__main__":
    main()
