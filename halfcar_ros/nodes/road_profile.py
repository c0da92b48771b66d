"""road_profile node: publishes ``/halfcar/road`` (the road of each step) for the configured road.

``ros2 run halfcar_ros road_profile --ros-args --params-file config/halfcar.yaml``

The road (seed sine, bump, ISO 8608 class, CSV, flat; ``road.*`` parameters) is the core's
``make_road(params)``; row k (:data:`halfcar_ros.topics.ROAD`) holds the road under both tyres at
t_k and t_(k+1).  The node stays :data:`LEAD` rows ahead of the plant (the plant needs row k before
it can publish state k):

* lockstep: once a road reader has matched (the plant's; one matching later, e.g. the recorder,
  gets the rows from the writer's history), the preload: rows 0 ..
  :data:`~halfcar_ros.topics.ROAD_PRELOAD_ROWS` - 1 (all of a run of up to 8 s at 1 kHz; the plant
  waits for them before it starts, so none of them is sent while it steps).  Then, whenever fewer
  than LEAD rows are left ahead of the plant's step, the next :data:`BATCH` rows: one burst every
  BATCH steps instead of one publish per step (TRANSIENT_LOCAL QoS: a reader that matches later,
  e.g. a restarted recorder, still gets the last rows).  The plant's step is the node's own ROS
  clock (``use_sim_time``: the plant's ``/clock``, published every ``clock_publish_every`` steps
  and while the plant waits for a row), read every :data:`POLL_S` on a steady-clock timer.  The
  node subscribes no per-step
  topic in lockstep: a ``/halfcar/state`` subscription cost this process a DDS delivery per step
  (~100 us of CPU per step measured across processes) and the plant's send one reader more.  It
  stays, every row out, until the plant's final step (its ``/clock`` at t_N) or until the plant has
  gone, so that a reader matching late still gets the rows; then it exits (code 0) once every row
  is acknowledged.
* realtime: on a wall-clock loop at ``min(sim.rate_hz, 100)`` Hz it publishes every row up to
  (latest state k) + LEAD (it starts once the plant's subscription has matched); the states are
  *polled* (``polled_subscription``: outside the executor, taken at each tick: the node only needs
  the newest step index).  The plant holds the road if a row is ever missing (counted,
  ``road_holds``).  It exits (code 0) when it has seen the final state (k = N): the plant waits for
  its state subscription before it starts, so it must not leave early.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from typing import Any

from halfcar_ros.core.roads import make_road, road_coverage_warning
from halfcar_ros.nodes.base import HalfcarNode
from halfcar_ros.nodes.polling import Polled
from halfcar_ros.nodes.reader_order import ReaderOrderGate
from halfcar_ros.nodes.runner import run_node
from halfcar_ros.topics import CLOCK_TOPIC, ROAD, ROAD_PRELOAD_ROWS, STATE, FloatArray

#: Rows published ahead of the plant's step (well below the QoS depth).
LEAD = 100
#: lockstep: rows published per burst (at most LEAD + BATCH rows ahead).
BATCH = 100
#: lockstep: period of the steady-clock timer that reads the plant's step from the ROS clock [s].
POLL_S = 0.002
#: lockstep: the same once every row is out (only the end of the run is left to notice) [s].
POLL_DONE_S = 0.05


class RoadProfileNode(HalfcarNode):
    """Publishes the ROAD rows of the run, :data:`LEAD` steps ahead of the plant."""

    NODE_NAME = "road_profile"
    ANNOUNCES_PARAMETERS = True
    #: lockstep: the ROS clock follows the plant's /clock (rclpy's TimeSource), not the states
    SIM_TIME_FROM_STATE = False

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.road = make_road(self.params)
        self.coverage_warning = road_coverage_warning(self.road, self.params)
        if self.coverage_warning is not None:
            self.log("warning", self.coverage_warning)
        self.pub = self.publisher(ROAD.name)
        self.next_k = 0
        self.latest_state_k = -1
        # realtime: the states are subscribed once the controller's reader is there (ReaderOrderGate)
        self.sub: Polled | None = None
        self.reader_gate = None if self.lockstep else ReaderOrderGate(self, STATE.name)
        if self.lockstep:
            self.preload = min(self.n_steps + 1, ROAD_PRELOAD_ROWS)
            self.plant_seen = False
            self.usage.cpu_first_message = time.process_time()  # no per-step message: count the CPU from here
            self.poll_timer: Any = None
            self.poll_every(POLL_S)

    def poll_every(self, period_s: float) -> None:
        """lockstep: run :meth:`poll` every ``period_s`` on a steady clock (replacing the timer before)."""
        if self.poll_timer is not None:
            self.poll_timer.cancel()
        self.poll_period = period_s
        self.poll_timer = self.steady_timer(period_s, self.poll)

    def poll(self) -> None:
        """lockstep: publish the next burst when fewer than LEAD rows are left ahead of the plant's step."""
        if self.done:
            return
        if self.next_k == 0:
            if self.pub.publisher.get_subscription_count() < 1:
                return  # sent live to a matched reader, not as a late joiner's repair of 8000 rows
            self.publish_until(self.preload - 1)
        k = round(self.get_clock().now().nanoseconds * 1e-9 / self.h)
        if k > self.latest_state_k:
            self.latest_state_k = k
        if self.next_k <= self.latest_state_k + LEAD:
            self.publish_until(self.latest_state_k + LEAD + BATCH - 1)
        if self.next_k > self.n_steps:
            self.wait_for_the_end()

    def wait_for_the_end(self) -> None:
        """lockstep, every row out: stay until the plant's final step, or until the plant has gone.

        The writer keeps the rows (TRANSIENT_LOCAL) for a reader that matches late (a recorder
        started late, or restarted); gone, it would take them with it.  Polled every
        :data:`POLL_DONE_S` from here on.
        """
        plant_clocks = self.count_publishers(CLOCK_TOPIC)
        if plant_clocks >= 1 and not self.plant_seen:
            self.plant_seen = True
            self.log("info", f"every row is out; staying until the plant's final step (its {CLOCK_TOPIC} is here)")
        if self.latest_state_k >= self.n_steps:
            self.finish()  # and (flush) the plant acknowledges every row before the node exits
        elif self.plant_seen and plant_clocks == 0:
            self.log("info", f"the plant's {CLOCK_TOPIC} is gone at step {self.latest_state_k}; exiting")
            self.finish()
        elif self.poll_period != POLL_DONE_S:
            self.poll_every(POLL_DONE_S)

    def publish_until(self, k_max: int) -> None:
        """Publish every row not yet published up to ``min(k_max, N)``."""
        k_max = min(k_max, self.n_steps)
        while self.next_k <= k_max:
            self.pub.publish_row(self.road.row(self.next_k, self.h))
            self.counters.msgs_out += 1
            self.next_k += 1

    def on_state(self, row: FloatArray) -> None:
        """realtime: note the plant's step; the run ends with the final state (k = N)."""
        k = self.accept_index(STATE, row)
        if k is not None:
            self.latest_state_k = k
            if k >= self.n_steps:
                self.finish()

    def tick(self) -> bool:
        if self.sub is None and self.reader_gate is not None and self.reader_gate.ready():
            self.sub = self.polled_subscription(STATE, self.on_state)
            self.log("warning" if self.reader_gate.timed_out else "info", self.reader_gate.waited_text())
        if self.sub is not None:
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
            + (f", preload {self.preload} rows" if self.lockstep else "")
        )

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = super().summary()
        out["rows_published"] = self.next_k
        # the newest plant step seen (lockstep: from /clock); 0, as every node says, before any
        out["steps_done"] = max(self.latest_state_k, 0)
        return out


def main(argv: Sequence[str] | None = None) -> None:
    sys.exit(run_node(RoadProfileNode.NODE_NAME, RoadProfileNode, argv, __doc__ or ""))


if __name__ == "__main__":
    main()
