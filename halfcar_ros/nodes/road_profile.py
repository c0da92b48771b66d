"""road_profile node: publishes ``/halfcar/road`` (the road of each step) for the configured road.

``ros2 run halfcar_ros road_profile --ros-args --params-file config/halfcar.yaml``

The road (seed sine, bump, ISO 8608 class, CSV, flat; ``road.*`` parameters) is the core's
``make_road(params)``; row k (:data:`halfcar_ros.topics.ROAD`) holds the road under both tyres at
t_k and t_(k+1).  The node stays :data:`LEAD` rows ahead of the plant, paced by the plant's
``/halfcar/state`` step index (the plant needs row k before it can publish state k):

* lockstep: rows 0 .. LEAD + BATCH - 1 at start; then, on the state k at which fewer than LEAD
  rows are left ahead, the next :data:`BATCH` rows (up to k + LEAD + BATCH - 1): one burst every
  BATCH steps instead of one publish per step (TRANSIENT_LOCAL QoS, so the rows published before
  the plant matched are delivered when it does).  The node still receives every state (it exits
  on the final one), but does not publish on most of them: a publish to the plant and the
  recorder costs 40-80 us of CPU in this process and wakes two others, on a 2-core machine where
  the plant and controller need the cores;
* realtime: on a wall-clock loop at ``min(sim.rate_hz, 100)`` Hz it publishes every row up to
  (latest state k) + LEAD (VOLATILE QoS: it starts once the plant's subscription has matched);
  the plant holds the road if a row is ever missing (counted, ``road_holds``).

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
BATCH = 50


class RoadProfileNode(HalfcarNode):  # type: ignore[misc, valid-type]
    """Publishes the ROAD rows of the run, :data:`LEAD` steps ahead of the plant."""

    NODE_NAME = "road_profile"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.road = make_road(self.params)
        self.pub = self.publisher(ROAD.name)
        self.next_k = 0
        self.latest_state_k = -1
        self.sub = self.subscribe(STATE, self.on_state)
        if self.lockstep:
            self.publish_until(LEAD + BATCH - 1)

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
