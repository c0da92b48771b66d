"""road_profile node: publishes ``/halfcar/road`` (the road of each step) for the configured road.

``ros2 run halfcar_ros road_profile --ros-args --params-file config/halfcar.yaml``

The road (seed sine, bump, ISO 8608 class, CSV, flat; ``road.*`` parameters) is the core's
``make_road(params)``; row k (:data:`halfcar_ros.topics.ROAD`) holds the road under both tyres at
t_k and t_(k+1).  A road is known in advance, so the node sends it ahead, in bursts, paced by the
plant's ``/clock`` (which it reads itself, every :data:`POLL_S`; no per-step message):

* once a road reader has matched (the plant's; a later one, e.g. the recorder, gets the rows from
  the writer's history), the preload: rows 0 .. :data:`~halfcar_ros.topics.ROAD_PRELOAD_ROWS` - 1
  in lockstep (all of a run of up to 8 s at 1 kHz), 0 .. :data:`~halfcar_ros.topics.REALTIME_ROAD_LEAD`
  - 1 in realtime; the plant waits for them before it starts;
* then, whenever fewer than the lead (lockstep :data:`LEAD`, realtime ``REALTIME_ROAD_LEAD``) rows
  are left ahead of the plant's step, the next :data:`BATCH` rows at once; sharing a loop (composed),
  a few rows per wake instead, and in realtime one per tick while the lead is full.

In realtime the lead is a second of road: a road_profile starved for less than that never makes
the plant hold the road.  The node stays, every row out, until the plant's final step (its
``/clock`` at t_N) or until the plant has gone, so a reader matching late still gets the rows;
then it exits 0 once every row is acknowledged.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from typing import Any

from rosgraph_msgs.msg import Clock

from halfcar_ros.core.roads import make_road, road_coverage_warning
from halfcar_ros.nodes.base import HalfcarNode
from halfcar_ros.nodes.polling import take_messages
from halfcar_ros.nodes.runner import run_node
from halfcar_ros.nodes.wait_loop import Every
from halfcar_ros.topics import CLOCK_TOPIC, REALTIME_ROAD_LEAD, ROAD, ROAD_PRELOAD_ROWS, decode_clock

#: lockstep: rows kept published ahead of the plant's step (well below the QoS depth).
LEAD = 100
#: Rows published per burst.
BATCH = 100
#: Sharing a loop with other nodes: rows published per wake at most (it is called every tick or turn);
#: sharing a realtime loop, one row per wake (per tick: what the plant takes) while the lead is full.
SHARED_WAKE_ROWS = 5
#: Sharing a loop, the preload goes out this many rows per wake, and the plant takes each chunk before
#: the next: a reader holding thousands of unread rows makes each publish to it cost several times
#: more (Fast DDS; doc/performance.md).
PRELOAD_CHUNK = 500
#: How often the plant's step is read from its /clock [s].
POLL_S = 0.005
#: The same once every row is out (only the end of the run is left to notice) [s].
POLL_DONE_S = 0.05


class RoadProfileNode(HalfcarNode):
    """Publishes the ROAD rows of the run, a lead of rows ahead of the plant."""

    NODE_NAME = "road_profile"
    ANNOUNCES_PARAMETERS = True

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.road = make_road(self.params)
        self.coverage_warning = road_coverage_warning(self.road, self.params)
        if self.coverage_warning is not None:
            self.log("warning", self.coverage_warning)
        self.pub = self.publisher(ROAD.name)
        self.clock_sub = self.untaken_reader(Clock, CLOCK_TOPIC, self.qos)
        self.lead = LEAD if self.lockstep else REALTIME_ROAD_LEAD
        self.preload = min(self.n_steps + 1, ROAD_PRELOAD_ROWS if self.lockstep else REALTIME_ROAD_LEAD)
        self.next_k = 0
        self.plant_k = -1
        self.plant_seen = False
        self.poll_s = POLL_S
        self.end_checks = Every(POLL_DONE_S)  # every row out: how often the run's end is looked for
        self.usage.cpu_first_message = time.process_time()  # no per-step message: count the CPU from here

    def wait_timeout_s(self) -> float:
        return self.poll_s

    def on_wake(self) -> None:
        """Publish the next burst when fewer than the lead are left ahead of the plant's step."""
        if self.done:
            return
        if self.next_k > self.n_steps and not self.end_checks.due(time.monotonic()):
            return  # every row out: the end is looked for every POLL_DONE_S (sharing a loop, it wakes every step)
        self.read_clock()
        if self.next_k < self.preload:
            if self.next_k == 0 and self.pub.publisher.get_subscription_count() < 1:
                return  # sent live to a matched reader, not as a late joiner's repair of the preload
            if self.shares_loop:  # in chunks, which the plant's turns take in between
                self.publish_until(min(self.preload, self.next_k + PRELOAD_CHUNK) - 1)
                if self.next_k < self.preload:
                    return
            else:
                self.publish_until(self.preload - 1)
        target = self.plant_k + self.lead + BATCH - 1
        if self.shares_loop:  # a few rows at every wake (every tick) instead of a burst that holds up the loop
            self.publish_until(min(target, self.next_k + self.rows_per_shared_wake() - 1))
        elif self.next_k <= self.plant_k + self.lead:
            self.publish_until(target)
        if self.next_k > self.n_steps:
            self.wait_for_the_end()

    def rows_per_shared_wake(self) -> int:
        """Sharing a loop: how many rows this wake may publish.

        In realtime one, while the lead is full: the plant's step is known from its ``/clock``, which
        comes every ``clock_publish_every`` ticks, and the rows that each one makes due would otherwise
        all go out in the next few ticks, on top of their work; one per tick keeps every tick's work
        the same.  Below the lead (it fell short), and in lockstep, :data:`SHARED_WAKE_ROWS`.
        """
        if self.lockstep or self.next_k <= self.plant_k + self.lead:
            return SHARED_WAKE_ROWS
        return 1

    def read_clock(self) -> None:
        """The plant's step from the newest ``/clock`` taken (and, in lockstep, this node's sim time)."""
        newest: float | None = None
        for blob, _info in take_messages(self.clock_sub):
            self.counters.msgs_in += 1
            newest = decode_clock(blob)
        if newest is not None:
            self.plant_k = max(self.plant_k, round(newest / self.h))
            self.set_sim_time(newest)

    def wait_for_the_end(self) -> None:
        """Every row out: stay until the plant's final step, or until the plant has gone.

        The writer keeps the rows (TRANSIENT_LOCAL) for a reader that matches late (a recorder
        started late, or restarted); gone, it would take them with it.
        """
        plant_clocks = self.count_publishers(CLOCK_TOPIC)
        if plant_clocks >= 1 and not self.plant_seen:
            self.plant_seen = True
            self.log("info", f"every row is out; staying until the plant's final step (its {CLOCK_TOPIC} is here)")
        if self.plant_k >= self.n_steps:
            self.finish()  # and (flush) the plant acknowledges every row before the node exits
        elif self.plant_seen and plant_clocks == 0:
            self.log("info", f"the plant's {CLOCK_TOPIC} is gone at step {max(self.plant_k, 0)}; exiting")
            self.finish()
        self.poll_s = POLL_DONE_S

    def publish_until(self, k_max: int) -> None:
        """Publish every row not yet published up to ``min(k_max, N)``."""
        k_max = min(k_max, self.n_steps)
        while self.next_k <= k_max:
            self.pub.publish_row(self.road.row(self.next_k, self.h))
            self.counters.msgs_out += 1
            self.next_k += 1

    def startup_text(self) -> str:
        r = self.params.road
        return (
            super().startup_text()
            + f"; road {r.type}, speed {r.speed:g} m/s, rear delay {'on' if r.rear_delay else 'off'}, "
            f"preload {self.preload} rows, lead {self.lead} rows"
        )

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = super().summary()
        out["rows_published"] = self.next_k
        # the newest plant step seen (from /clock); 0, as every node says, before any
        out["steps_done"] = max(self.plant_k, 0)
        return out


def main(argv: Sequence[str] | None = None) -> None:
    sys.exit(run_node(RoadProfileNode.NODE_NAME, RoadProfileNode, argv, __doc__ or ""))


if __name__ == "__main__":
    main()
