"""power_monitor node: integrates actuator power and energy (MODEL.md section 7), ``/halfcar/power``.

``ros2 run halfcar_ros power_monitor --ros-args --params-file config/halfcar.yaml``

Answers every ``/halfcar/state`` row k with power row k (:data:`halfcar_ros.topics.POWER`) from
the core ``PowerMonitor`` (trapezoidal integration over the state samples).  An observer whose
integrals need every state, in order, it takes them in bursts: every :data:`POLL_S` it takes what
has arrived (a subscription outside the executor) and answers each state at once, so a burst of
power rows goes out together.  Its slack is the QoS history (seconds of plant progress); nothing
waits for the power rows.  Should a state ever be lost (the node starved for longer than the
history lasts), the node does not integrate across the gap: it ends with exit code 1 and one error
line naming the missing steps.  So it does when the plant's state writer has gone with states still
missing (their delivery needs the writer: a plant that ended before this node had acknowledged
them, e.g. while it was starved), at once instead of waiting for states that cannot come.  It
exits 0 after the final state (k = N).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from typing import Any

from halfcar_ros.core.power import PowerMonitor
from halfcar_ros.nodes.base import HalfcarNode
from halfcar_ros.nodes.polling import Polled
from halfcar_ros.nodes.reader_order import ReaderOrderGate
from halfcar_ros.nodes.runner import run_node
from halfcar_ros.topics import POWER, STATE

#: How often the states are taken [s].
POLL_S = 0.01
#: Power rows go out this many at a time (nothing waits for them; a burst costs a reader one
#: wake-up instead of one per row); the rest at the end.
POWER_BATCH = 10
#: Sharing a loop with other nodes: the most states one wake takes (a backlog is worked off a few per tick).
SHARED_WAKE_STATES = 5
#: How often the plant's state writer is looked for (:meth:`PowerMonitorNode.watch_plant`) [s].
WRITER_CHECK_S = 0.1


class PowerMonitorNode(HalfcarNode):
    """Answers each ``/halfcar/state`` row with a ``/halfcar/power`` row."""

    NODE_NAME = "power_monitor"
    ANNOUNCES_PARAMETERS = True

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.monitor = PowerMonitor(self.params)
        self.pub = self.publisher(POWER.name)
        self.steps_done = -1
        self.jumped_to: float | None = None  # lockstep: the step of the latest state that jumped ahead
        self.last_row: list[float] | None = None
        self.sub: Polled | None = None  # created once the controller's reader is there (ReaderOrderGate)
        self.reader_gate = ReaderOrderGate(self, STATE.name)
        self.pending: list[list[float]] = []
        self.plant_seen = False
        self.writer_check_at = 0.0

    def wait_timeout_s(self) -> float:
        return POLL_S

    def on_wake(self) -> None:
        """Answer the states received since the last wake (after the controller's reader is there)."""
        if self.done:
            return
        if self.sub is None:
            if not self.reader_gate.ready():
                return
            self.sub = self.polled_subscription(STATE, self.on_state, values=True)
            self.log("warning" if self.reader_gate.timed_out else "info", self.reader_gate.waited_text())
        # sharing a loop: a few states per wake (it is called every tick), each answered at once
        self.sub.poll(SHARED_WAKE_STATES if self.shares_loop else 0)
        if len(self.pending) >= (1 if self.shares_loop else POWER_BATCH):
            self.publish_pending()
        self.watch_plant(self.sub)

    def watch_plant(self, sub: Polled) -> None:
        """End with an error once the plant's state writer has gone and, everything it delivered taken,
        states are still missing: nothing can send them now."""
        now = time.monotonic()
        if self.done or now < self.writer_check_at:
            return
        self.writer_check_at = now + WRITER_CHECK_S
        if sub.get_publisher_count() > 0:
            self.plant_seen = True
            return
        if not self.plant_seen:
            return
        sub.poll()  # what the writer delivered before it went
        if not self.done:
            after = f"after state {self.steps_done}" if self.steps_done >= 0 else "before any state"
            self.fail(
                f"{STATE.name}: the plant's writer has gone {after}; states {self.steps_done + 1}..{self.n_steps} "
                "never arrived, and the energy integrals would stop short"
            )

    def publish_pending(self) -> None:
        rows, self.pending = self.pending, []
        for power in rows:
            self.pub.publish_values(power)

    def finish(self) -> None:
        self.publish_pending()
        super().finish()

    def on_state(self, row: tuple[float, ...]) -> None:
        if self.done:
            return
        k_value = row[1]
        if k_value.is_integer() and self.steps_done + 1 < k_value <= self.n_steps:
            # a jump ahead: one stray message (rejected as out of order below) or lost states, if the
            # states go on from there (or it is the final one)
            if k_value == self.n_steps or (self.jumped_to is not None and k_value == self.jumped_to + 1):
                last = (k_value if k_value == self.n_steps or self.jumped_to is None else self.jumped_to) - 1
                self.fail(
                    f"{STATE.name}: states {self.steps_done + 1}..{last:g} were lost (this node fell more than "
                    "the QoS history behind the plant); the energy integrals would skip them"
                )
                return
            self.jumped_to = k_value
        else:
            self.jumped_to = None
        k = self.accept_index(STATE, row)
        if k is None:
            return
        self.plant_seen = True  # (should its writer go before the next look for it)
        power = self.monitor.update_values(row)
        self.pending.append(power)
        self.counters.msgs_out += 1
        self.steps_done = k
        self.last_row = power
        if k >= self.n_steps:
            self.finish()

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = super().summary()
        # the index of the newest state answered = the intervals integrated; 0 (not -1) before any
        out["steps_done"] = max(self.steps_done, 0)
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
