"""The plant's start-up gate: step 0 waits for the state subscribers, a command publisher and the road's first rows.

Process start-up and discovery on a loaded machine take seconds, so the nodes may start in any
order: the plant waits up to :data:`STARTUP_TIMEOUT_S`, says every :data:`WAITING_REPORT_S` what it
still waits for, and then fails naming it.  The road's first rows are its preload: rows 0 ..
``preload_last`` (lockstep :data:`~halfcar_ros.topics.ROAD_PRELOAD_ROWS`, realtime
:data:`~halfcar_ros.topics.REALTIME_ROAD_LEAD` of them).  A road source that sends no preload
(``bag_player`` at the recorded speed, a node of one's own) gets :data:`ROAD_PRELOAD_WAIT_S` after
its row 0; then the plant starts with the rows it has (one log line).
"""

from __future__ import annotations

import time
from typing import Protocol

from halfcar_ros.nodes.local_params import GRAPH_STATE_SUBSCRIBERS
from halfcar_ros.nodes.polling import Polled
from halfcar_ros.nodes.publisher import Pub
from halfcar_ros.topics import COMMAND, REALTIME_ROAD_LEAD, ROAD, ROAD_PRELOAD_ROWS, STATE

#: How long the plant waits for its peers before step 0 [s].
STARTUP_TIMEOUT_S = 60.0
#: Before the start, the plant says what it is still waiting for every this many seconds.
WAITING_REPORT_S = 5.0
#: How long after road row 0 the plant waits for the rest of the preload before it starts with the
#: rows it has [s].
ROAD_PRELOAD_WAIT_S = 2.0


class Plant(Protocol):
    """What the gate reads of the plant."""

    lockstep: bool
    n_steps: int
    state_pub: Pub
    command_sub: Polled
    road_rows: dict[int, tuple[float, ...]]

    def have_road(self, k: int, most: int = 0) -> bool: ...

    def log(self, severity: str, message: str) -> None: ...

    def fail(self, message: str) -> None: ...


class StartGate:
    """Whether the plant may publish state 0 (:meth:`ready`); :attr:`started` once it has."""

    def __init__(self, plant: Plant, wait_for_subscribers: int) -> None:
        self.plant = plant
        self.wait_for_subscribers = wait_for_subscribers if wait_for_subscribers >= 0 else GRAPH_STATE_SUBSCRIBERS
        rows = ROAD_PRELOAD_ROWS if plant.lockstep else REALTIME_ROAD_LEAD
        #: the step of the last preloaded road row (all rows 0..this are in hand before state 0)
        self.preload_last = min(plant.n_steps, rows - 1)
        self.started = False
        self.wall_start_wait = time.monotonic()
        self._road_first_seen: float | None = None
        self._preload_short = False
        self._next_report = WAITING_REPORT_S

    def ready(self) -> bool:
        plant = self.plant
        # the preload's rows into hand as they come, while the peers match too: a reader left holding
        # thousands of unread rows makes each of the road's publishes cost several times more
        preloaded = plant.have_road(self.preload_last)
        return (
            plant.state_pub.publisher.get_subscription_count() >= self.wait_for_subscribers
            and plant.command_sub.get_publisher_count() >= 1
            and self.road_ready(preloaded)
        )

    def road_ready(self, preloaded: bool) -> bool:
        """The preload is in hand (``preloaded``), or row 0 and :data:`ROAD_PRELOAD_WAIT_S` of waiting for the rest."""
        plant = self.plant
        if preloaded:
            return True
        if 0 not in plant.road_rows:
            return False
        now = time.monotonic()
        if self._road_first_seen is None:
            self._road_first_seen = now
        if now - self._road_first_seen < ROAD_PRELOAD_WAIT_S:
            return False
        if not self._preload_short:
            self._preload_short = True
            plant.log(
                "info",
                f"starting with road rows 0..{max(plant.road_rows)} of the preload 0..{self.preload_last} "
                f"({ROAD_PRELOAD_WAIT_S:g} s after row 0; the road source sends no preload)",
            )
        return True

    def report_waiting(self, now: float, mode: str) -> None:
        """Every :data:`WAITING_REPORT_S` one line saying what is missing; the error after :data:`STARTUP_TIMEOUT_S`."""
        waited = now - self.wall_start_wait
        if waited > STARTUP_TIMEOUT_S:
            self.plant.fail(f"{mode} start-up: waited {STARTUP_TIMEOUT_S:g} s for {self.waiting_for()}")
        elif waited >= self._next_report:
            self._next_report += WAITING_REPORT_S
            self.plant.log(
                "info", f"waiting {waited:.0f} s for {self.waiting_for()} (gives up after {STARTUP_TIMEOUT_S:g} s)"
            )

    def waiting_for(self) -> str:
        plant = self.plant
        missing = []
        have = plant.state_pub.publisher.get_subscription_count()
        if have < self.wait_for_subscribers:
            missing.append(f"{self.wait_for_subscribers} subscribers of {STATE.name} (have {have})")
        if plant.command_sub.get_publisher_count() < 1:
            missing.append(f"a publisher of {COMMAND.name} (is the controller running?)")
        if not plant.have_road(0):
            missing.append(f"road row 0 on {ROAD.name} (is road_profile running?)")
        return ", ".join(missing) or "nothing"
