"""road_profile node: publishes ``/halfcar/road`` (the road of each step) for the configured road.

``ros2 run halfcar_ros road_profile --ros-args --params-file config/halfcar.yaml``

The road (seed sine, bump, ISO 8608 class, CSV, flat; ``road.*`` parameters) is the core's
``make_road(params)``; row k (:data:`halfcar_ros.topics.ROAD`) holds the road under both tyres at
t_k and t_(k+1).  The node stays :data:`LEAD` rows ahead of the plant, paced by the plant's
``/halfcar/state`` step index (the plant needs row k before it can publish state k):

* lockstep: rows 0 .. LEAD + BATCH - 1 at start; then, on the state k at which fewer than LEAD
  rows are left ahead, the next :data:`BATCH` rows (up to k + LEAD + BATCH - 1): one burst every
  BATCH steps instead of one publish per step (TRANSIENT_LOCAL QoS, so the rows published before
  the plant matched are delivered when it does);
* realtime: on a wall-clock loop at ``min(sim.rate_hz, 100)`` Hz it publishes every row up to
  (latest state k) + LEAD (it starts once the plant's subscription has matched); the plant holds
  the road if a row is ever missing (counted, ``road_holds``).

The states are *polled* (``polled_subscription``: a subscription outside the executor, taken in
bursts): every :data:`POLL_S` on a steady-clock timer in lockstep, at each tick in realtime.  The
node only needs the newest step index, and a state delivered one by one cost this process an
executor wake-up and a callback per step -- measured at 1 kHz realtime ~175 us of CPU per state,
18 % of a core on a 2-core machine where the plant and the controller need the cores; a publish
per step cost another 40-80 us (hence the bursts).  The lead (50..150 rows in lockstep, i.e.
tens of ms of plant progress) is far longer than the poll period.

It exits (code 0) when it has seen the final state (lockstep) or published row N (realtime).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import Any

from halfcar_ros.core.roads import make_road
from halfcar_ros.nodes.common import make_node_class, run_node
from halfcar_ros.topics import ROAD, STATE, FloatArray

HalfcarNode = make_node_class()

#: Rows published ahead of the plant's step (well below the QoS depth).
LEAD = 50
#: lockstep: rows published per burst (at most LEAD + BATCH rows ahead).
BATCH = 100
#: lockstep: period of the steady-clock timer that polls the states [s].
POLL_S = 0.004


class RoadProfileNode(HalfcarNode):  # type: ignore[misc, valid-type]
    """Publishes the ROAD rows of the run, :data:`LEAD` steps ahead of the plant."""

    NODE_NAME = "road_profile"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.road = make_road(self.params)
        self.pub = self.publisher(ROAD.name)
        self.next_k = 0
        self.latest_state_k = -1
        self.sub = self.polled_subscription(STATE, self.on_state)
        if self.lockstep:
            from rclpy.clock import Clock, ClockType

            self.publish_until(LEAD + BATCH - 1)
            # steady clock: the node's own clock is sim time, which only moves with the states
            self.poll_timer = self.create_timer(POLL_S, self.poll, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def poll(self) -> None:
        """Take the states received since the last poll."""
        if not self.done:
            self.sub.poll()

    def publish_until(self, k_max: int) -> None:
        """Publish every row not yet published up to ``min(k_max, N)``."""
        k_max = min(k_max, self.n_steps)
        while self.next_k <= k_max:
            self.pub.publish_row(self.road.row(self.next_k, self.h))
            self.counters.msgs_out += 1
            self.next_k += 1

    def on_state(self, row: FloatArray) -> None:
        k = self.accept_index(STATE, row)
        if k is None:
            return
        self.latest_state_k = k
        if self.lockstep and self.next_k <= k + LEAD:
            self.publish_until(k + LEAD + BATCH - 1)
        if k >= self.n_steps:
            self.finish()

    def tick(self) -> bool:
        self.sub.poll()
        if self.done:
            return True
        if self.next_k == 0 and self.pub.publisher.get_subscription_count() < 1:
            return False  # realtime: nobody to send the first rows to yet
        self.publish_until(self.latest_state_k + LEAD)
        return True

    def tick_rate_hz(self) -> float | None:
        return min(self.params.sim.rate_hz, 100.0)

    def startup_text(self) -> str:
        r = self.params.road
        return (
            super().startup_text()
            + f"; road {r.type}, speed {r.speed:g} m/s, rear delay {'on' if r.rear_delay else 'off'}, lead {LEAD} rows"
        )

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = super().summary()
        out["rows_published"] = self.next_k
        out["steps_done"] = self.latest_state_k
        return out


def main(argv: Sequence[str] | None = None) -> None:
    sys.exit(run_node(RoadProfileNode.NODE_NAME, RoadProfileNode, argv, __doc__ or ""))


if __name__ == "__main__":
    main()
