"""controller node: the composite / conventional adaptive backstepping law, or passive.

``ros2 run halfcar_ros controller --ros-args --params-file config/halfcar.yaml -p algorithm:=composite``

Subscribes ``/halfcar/state``; publishes ``/halfcar/command`` (``t, k, u_f, u_r``: the command of
step k, computed from state k) and ``/halfcar/controller_state`` (estimates, errors, references)
from the core ``make_controller(params).step_values(state)`` (the state taken as a tuple of
floats: no numpy on the path from a state to its command).  ``controller.algorithm`` selects the
law (passive, conventional, composite); the node-local parameter ``algorithm`` is an alias that
wins when set.

* lockstep: answers every state k < N at once (the plant waits for command k);
* realtime: a wall-clock loop at ``sim.rate_hz`` steps the law on the newest state received since
  the previous tick (older unprocessed states are counted as ``states_skipped``).  The state
  subscription keeps the newest 10 states only (``latest_only_qos``): a controller (re)started
  mid-run is not made to work through the writer's 10 s of history first.

No command is computed for the final state (k = N), as in the offline loop; the node then exits
(code 0).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from typing import Any

from halfcar_ros.core.controllers import make_controller
from halfcar_ros.nodes.base import HalfcarNode
from halfcar_ros.nodes.qos import latest_only_qos
from halfcar_ros.nodes.runner import run_node
from halfcar_ros.topics import COMMAND, CONTROLLER_STATE, STATE


class ControllerNode(HalfcarNode):
    """Answers ``/halfcar/state`` k with ``/halfcar/command`` k and ``/halfcar/controller_state`` k."""

    NODE_NAME = "controller"
    ANNOUNCES_PARAMETERS = True

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.algorithm = self.params.controller.algorithm
        self.controller = make_controller(self.params)
        self.cmd_pub = self.publisher(COMMAND.name)
        self.cs_pub = self.publisher(CONTROLLER_STATE.name)
        # realtime: only the newest state matters (a (re)started controller skips the old history)
        self.sub = self.subscribe(STATE, self.on_state, qos=None if self.lockstep else latest_only_qos(), values=True)
        self.pending: tuple[float, ...] | None = None
        self.steps_done = 0
        self.states_skipped = 0
        self.compute_s = 0.0
        self.publish_s = 0.0
        self.last_k = -1

    def on_state(self, row: tuple[float, ...]) -> None:
        k = self.accept_index(STATE, row)
        if k is None:
            return
        if self.lockstep:
            self.process(row)
        else:
            if self.pending is not None:
                self.states_skipped += 1
            self.pending = row

    def process(self, row: tuple[float, ...]) -> None:
        k = int(row[1])
        self.last_k = k
        if k >= self.n_steps:
            self.finish()
            return
        started = time.perf_counter()
        u_f, u_r, cs_row = self.controller.step_values(row)
        stepped = time.perf_counter()
        self.cmd_pub.publish_values((row[0], row[1], u_f, u_r))
        self.cs_pub.publish_values(cs_row)
        done = time.perf_counter()
        self.compute_s += stepped - started
        self.publish_s += done - stepped
        self.counters.msgs_out += 2
        self.steps_done += 1

    def tick(self) -> bool:
        if self.pending is not None:
            row, self.pending = self.pending, None
            self.process(row)
        return True

    def tick_rate_hz(self) -> float | None:
        return self.params.sim.rate_hz

    def startup_text(self) -> str:
        c = self.params.controller
        return (
            super().startup_text() + f"; algorithm {self.algorithm}, regression {c.regression}, "
            f"k = ({c.k_1:g}, {c.k_2:g}, {c.k_3:g}, {c.k_4:g}), M_hat_0 {c.M_hat_0:g} kg, I_hat_0 {c.I_hat_0:g} kg m^2"
        )

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = super().summary()
        out["algorithm"] = self.algorithm
        out["steps_done"] = self.steps_done
        out["states_skipped"] = self.states_skipped
        out["compute_us_mean"] = 1e6 * self.compute_s / self.steps_done if self.steps_done else 0.0
        out["publish_us_mean"] = 1e6 * self.publish_s / self.steps_done if self.steps_done else 0.0
        out["M_hat"] = float(self.controller.M_hat)
        out["I_hat"] = float(self.controller.I_hat)
        return out

    def summary_keys(self) -> tuple[str, ...]:
        return ("algorithm", "states_skipped", "compute_us_mean", "publish_us_mean", "M_hat", "I_hat")


def main(argv: Sequence[str] | None = None) -> None:
    sys.exit(run_node(ControllerNode.NODE_NAME, ControllerNode, argv, __doc__ or ""))


if __name__ == "__main__":
    main()
