"""plant_simulator node: integrates the half-car, publishes ``/halfcar/state`` and ``/clock``.

``ros2 run halfcar_ros plant_simulator --ros-args --params-file config/halfcar.yaml``

All numerics are the core ``PlantRunner`` (fixed-step RK4, cubic Hermite road inside a step), the
object the offline ``simulate`` uses, in the same order, so a lockstep run equals the offline run
to round-off.  It takes ``/halfcar/road`` and ``/halfcar/command`` itself (subscriptions outside
the executor, validated: layout, length, finite, step index; a rejected message is counted and
never integrated).  Before step 0 it waits (:class:`~halfcar_ros.nodes.plant_startup.StartGate`)
for its state subscribers, a command publisher and the road's first rows.

* lockstep (the plant owns time): publish state k once road row k is there; advance to k + 1 when
  command k is there; wait on both in ``rcl_wait``.  A command or road row that does not arrive
  within ``sim.lockstep_timeout`` ends the run with one error line naming what is missing.
* realtime: a wall-clock loop at ``sim.rate_hz`` (:class:`~halfcar_ros.nodes.rate_loop.RateLoop`);
  tick k publishes state k and advances with the newest command (zero-order hold; passive while it
  is older than ``sim.command_timeout``: :class:`~halfcar_ros.core.command_hold.CommandHold`).  A
  missing road row is held at the newest row's end (``road_holds``).

``/clock`` (t_k) goes out every ``clock_publish_every`` steps and at the final step: road_profile
paces itself on it, and in lockstep it is the graph's sim time.  State N is the last message;
the node exits 0 once every reader has acknowledged it.  doc/timing-modes.md has the protocol.
"""

from __future__ import annotations

import functools
import sys
import time
from collections.abc import Sequence
from typing import Any

from rclpy.subscription import Subscription
from rosgraph_msgs.msg import Clock

from halfcar_ros.core.command_hold import CommandHold
from halfcar_ros.core.plant import PlantDivergedError, PlantRunner
from halfcar_ros.nodes import hop_trace
from halfcar_ros.nodes.base import HalfcarNode
from halfcar_ros.nodes.plant_startup import StartGate
from halfcar_ros.nodes.qos import LOCKSTEP_DEPTH, every_nth_depth, latest_only_qos
from halfcar_ros.nodes.reports import FALLBACK_END, FALLBACK_START, PROGRESS, STARTED
from halfcar_ros.nodes.runner import run_node
from halfcar_ros.topics import CLOCK_TOPIC, COMMAND, REALTIME_ROAD_LEAD, ROAD, STATE, encode_clock

#: A validated ROAD or COMMAND row as Python floats (``Codec.decode_values``).
Row = tuple[float, ...]

#: lockstep: the watchdog's period (start-up checks, the lockstep timeout, /clock while waiting) [s].
WATCHDOG_S = 0.05
#: Road rows taken per step while fewer than the rows ahead are in hand (a whole burst at once would
#: hold up the step that takes it).
ROAD_TAKE_PER_STEP = 3
#: lockstep: rows in hand ahead of the step; the rest wait in the reader (the road sends none during
#: a run of up to 8 s, its preload).
ROAD_AHEAD = 20
#: realtime: rows in hand ahead of the tick: all the road sends (its lead and a burst), so the reader
#: holds few.  Each of the road's publishes costs more the more unread rows a reader of it holds
#: (Fast DDS, about 13 us more per 1000; doc/performance.md), and the road publishes at the rate.
REALTIME_ROAD_AHEAD = 2 * REALTIME_ROAD_LEAD
#: realtime: road rows a tick takes at most while looking for the row it needs (then it holds the road).
ROAD_SEARCH_PER_TICK = 30


class PlantSimulatorNode(HalfcarNode):
    """The plant: owns time in lockstep, a precise wall-clock loop in realtime."""

    NODE_NAME = "plant_simulator"
    ANNOUNCES_PARAMETERS = True
    USE_SIM_TIME_IN_LOCKSTEP = False

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.runner = PlantRunner(self.params)
        self.clock_every = int(self.local_params["clock_publish_every"])
        self.state_pub = self.publisher(STATE.name)
        self.clock_pub = self.publisher(CLOCK_TOPIC, Clock, depth=every_nth_depth(self.qos.depth, self.clock_every))
        #: the road rows taken and not yet used, every key at or after the plant's step
        self.road_rows: dict[int, Row] = {}
        self.road_ahead = ROAD_AHEAD if self.lockstep else REALTIME_ROAD_AHEAD
        self.last_road: Row | None = None
        self.command: Row | None = None  # lockstep: command of the current step; realtime: newest
        self.state_published = False
        self.road_sub = self.polled_subscription(ROAD, self.on_road, values=True)
        # realtime: the newest command only, best effort (nodes.qos.latest_only_qos)
        command_qos = None if self.lockstep else latest_only_qos()
        self.command_sub = self.polled_subscription(COMMAND, self.on_command, values=True, qos=command_qos)
        self.gate = StartGate(self, int(self.local_params.get("wait_for_subscribers", -1)))
        self.hold = CommandHold(self.params)
        self.last_progress = time.monotonic()
        self.last_watchdog = time.monotonic()
        self.road_holds = 0
        self.steps_done = 0
        self.step_wall_s = 0.0
        self.wall_first_state: float | None = None
        self.wall_preload_end: float | None = None
        self._applied_age = 0.0
        self._applied_fallback = 0.0
        self._next_progress = 1.0

    # -- inputs ------------------------------------------------------------------------------
    def on_road(self, row: Row) -> None:
        k = self.accept_index(ROAD, row)
        if k is None:
            return
        if k < self.runner.k:
            self.reject("late", f"{ROAD.name}: row {k} arrived after the plant passed it (at step {self.runner.k})")
            return
        if k > self.runner.k + LOCKSTEP_DEPTH:
            self.reject("out_of_window", f"{ROAD.name}: row {k} is too far ahead (plant at step {self.runner.k})")
            return
        self.road_rows[k] = row

    def on_command(self, row: Row) -> None:
        if not self.lockstep:
            if self.accept_index(COMMAND, row) is not None:
                self.command = row  # the newest
            return
        k_value = row[1]
        current = self.runner.k
        if k_value != current or not self.state_published or self.command is not None:
            reason = "repeated" if (k_value < current or (k_value == current and self.command is not None)) else None
            self.reject(
                reason or "out_of_order",
                f"{COMMAND.name}: command for step {k_value:g} while the plant waits for {current}",
            )
            return
        self.command = row
        hop_trace.mark("plant_command_taken", current)

    def have_road(self, k: int, most: int = 0) -> bool:
        """Whether road row k is there, after taking the rows that have arrived (a few at a time, at
        most ``most`` if > 0) if it was not."""
        taken = 0
        while k not in self.road_rows and (not most or taken < most):
            got = self.road_sub.poll(ROAD_TAKE_PER_STEP)
            if not got:
                break
            taken += got
        return k in self.road_rows

    def top_up_road(self) -> None:
        """A few more road rows while fewer than ``road_ahead`` are in hand (the burst spread over steps)."""
        if len(self.road_rows) < self.road_ahead:
            self.road_sub.poll(ROAD_TAKE_PER_STEP)

    # -- the loops' hooks --------------------------------------------------------------------
    def wait_inputs(self) -> Sequence[Subscription]:
        """lockstep: the command of the step, and the road while its row is missing."""
        if self.done or not self.lockstep or not self.gate.started:
            return ()
        if self.state_published:
            return (self.command_sub.subscription,)
        return (self.command_sub.subscription, self.road_sub.subscription)

    def wait_timeout_s(self) -> float:
        return WATCHDOG_S

    def on_wake(self) -> None:
        """lockstep: take what arrived, step as far as it allows, and the watchdog every WATCHDOG_S.

        (realtime: the rate loop's ``tick`` does all of it.)"""
        if self.done or not self.lockstep:
            return
        hop_trace.mark("plant_woke", self.runner.k)
        self.command_sub.poll()
        self.pump()
        now = time.monotonic()
        if now - self.last_watchdog >= WATCHDOG_S:
            self.last_watchdog = now
            self.watchdog(now)

    # -- lockstep ----------------------------------------------------------------------------
    def pump(self) -> None:
        """Advance as far as the received road rows and commands allow."""
        if self.done:
            return
        if not self.gate.started:
            if not self.gate.ready():
                return
            self.start()
        runner = self.runner
        while True:
            k = runner.k
            if not self.state_published:
                if not self.have_road(k):
                    return  # waiting for it (the road is in the wait set)
                self.publish_state(self.road_rows[k], 0.0, 0.0)
                self.last_progress = time.monotonic()
                if k >= self.n_steps:
                    self.finish()
                    return
            command = self.command
            if command is None:
                self.top_up_road()  # while the command is on its way
                return
            road = self.road_rows.pop(k)
            started = time.perf_counter()
            try:
                runner.advance_values(command[2], command[3], road)
            except PlantDivergedError as exc:
                self.fail(str(exc))
                return
            self.step_wall_s += time.perf_counter() - started
            hop_trace.mark("plant_advanced", k)
            self.command = None
            self.state_published = False
            self.steps_done += 1
            if self.steps_done == self.gate.preload_last + 1:
                self.wall_preload_end = time.monotonic()  # the next step needs the first row beyond the preload

    def watchdog(self, now: float) -> None:
        if not self.gate.started:
            self.pump()
            if not self.gate.started:
                self.gate.report_waiting(now, "lockstep")
            return
        if not self.state_published:
            self.publish_clock()  # waiting for a road row: tell road_profile where the plant is
        if now - self.last_progress > self.params.sim.lockstep_timeout:
            k = self.runner.k
            if not self.state_published:
                what = f"road row {k} on {ROAD.name} (is road_profile running?)"
            else:
                what = f"command for step {k} on {COMMAND.name} (is the controller running?)"
            self.fail(
                f"lockstep timeout: no {what} within sim.lockstep_timeout = {self.params.sim.lockstep_timeout:g} s "
                f"(t = {self.runner.t:.4f} s, step {k} of {self.n_steps})"
            )

    # -- realtime ----------------------------------------------------------------------------
    def tick(self) -> bool:
        if self.done:
            return False
        if not self.gate.started:
            if self.gate.ready():
                self.start()  # step 0 in the next period: the start's logging is not part of a counted tick
            else:
                self.gate.report_waiting(time.monotonic(), "realtime")
            return False
        runner = self.runner
        k = runner.k
        self.command_sub.poll()
        road = self.road_for(k)
        self.publish_state(road, self._applied_age, self._applied_fallback)
        if k >= self.n_steps:
            self.finish()
            return True
        self.top_up_road()  # after the state: the controller's answer is on its way meanwhile
        t = runner.t
        applied = self.hold.apply(k, t, self.command)
        try:
            runner.advance_values(applied.u_f, applied.u_r, road)
        except PlantDivergedError as exc:
            self.fail(str(exc))
            return True
        if applied.change is not None:
            self.fallback_changed(applied.change, t, applied.age)
        self._applied_age = applied.age
        self._applied_fallback = 1.0 if applied.fallback else 0.0
        self.steps_done += 1
        return True

    def road_for(self, k: int) -> Row:
        """realtime: road row k, or (late) the road held at the end of the newest row (``road_holds``)."""
        if not self.have_road(k, ROAD_SEARCH_PER_TICK):
            self.road_holds += 1
            end = tuple(self.last_road[6:10]) if self.last_road is not None else (0.0, 0.0, 0.0, 0.0)
            self.last_road = (k * self.h, float(k), *end, *end)
            return self.last_road
        road = self.road_rows.pop(k)  # none older is in hand: ``on_road`` turns a row behind the plant away
        self.last_road = road
        return road

    def fallback_changed(self, started: bool, t: float, age: float) -> None:
        if started:
            self.log("warning", f"passive fallback at t = {t:.3f} s: command age {age * 1e3:.1f} ms")
            self.status(FALLBACK_START, t=t, age=age)
        else:
            self.log("info", f"command back at t = {t:.3f} s (age {age * 1e3:.2f} ms)")
            self.status(FALLBACK_END, t=t, age=age)

    def tick_rate_hz(self) -> float | None:
        return self.params.sim.rate_hz

    # -- both --------------------------------------------------------------------------------
    def start(self) -> None:
        self.gate.started = True
        waited = time.monotonic() - self.gate.wall_start_wait
        self.wall_first_state = time.monotonic()
        self.log(
            "info",
            f"peers present after {waited:.2f} s ({self.state_pub.publisher.get_subscription_count()} "
            f"subscribers of {STATE.name}); starting",
        )
        self.status(STARTED, waited_s=waited)

    def publish_state(self, road: Row, age: float, fallback: float) -> None:
        runner = self.runner
        t = runner.t
        # first: it is on the critical path (plant -> controller -> plant)
        hop_trace.mark("plant_state_publish", runner.k)
        self.state_pub.publish_values(runner.state_values(road, age, fallback))
        hop_trace.mark("plant_state_published", runner.k)
        self.counters.msgs_out += 1
        if runner.k % self.clock_every == 0 or runner.k >= self.n_steps:
            self.publish_clock()
        self.state_published = True
        if t + 1e-12 >= self._next_progress:
            self._next_progress += 1.0
            if self.rate_loop is not None:  # realtime: a log line and an event take a tick's slack, not its time
                self.rate_loop.defer(functools.partial(self.report_progress, t))
            else:
                self.report_progress(t)

    def report_progress(self, t: float) -> None:
        """The once-a-second progress line and ``progress`` event (run_graph's progress bar reads it)."""
        self.log("info", f"progress t = {t:.3f} / {self.params.sim.duration:g} s")
        self.status(PROGRESS, t=t)

    def publish_clock(self) -> None:
        """``/clock`` = the current t_k."""
        self.clock_pub.publish(encode_clock(self.runner.t))
        self.counters.msgs_out += 1

    # -- reporting ---------------------------------------------------------------------------
    def startup_text(self) -> str:
        s = self.params.sim
        extra = (
            f"; lockstep_timeout {s.lockstep_timeout:g} s"
            if self.lockstep
            else f"; command_timeout {s.command_timeout * 1e3:g} ms"
        )
        return (
            super().startup_text() + f"; RK4 substeps {s.substeps}, u_max {self.params.vehicle.u_max:g} N; waits for "
            f"{self.gate.wait_for_subscribers} state subscribers and road rows 0..{self.gate.preload_last}" + extra
        )

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = super().summary()
        out["steps_done"] = self.steps_done
        out["t_end"] = self.runner.t
        if self.wall_first_state is not None and self.steps_done:
            end = self.usage.wall_finished if self.usage.wall_finished is not None else time.monotonic()
            out["step_time_us"] = 1e6 * (end - self.wall_first_state) / self.steps_done
            out["loop_wall_s"] = round(end - self.wall_first_state, 6)
            out["advance_us_mean"] = 1e6 * self.step_wall_s / self.steps_done if self.lockstep else None
            preloaded = self.gate.preload_last + 1
            if self.lockstep and self.wall_preload_end is not None and self.steps_done > preloaded:
                # the two phases of a run longer than the preload (road bursts only in the second)
                out["step_time_us_preloaded"] = 1e6 * (self.wall_preload_end - self.wall_first_state) / preloaded
                out["step_time_us_beyond_preload"] = 1e6 * (end - self.wall_preload_end) / (self.steps_done - preloaded)
        if not self.lockstep:
            out.update(self.hold.report())
            out["road_holds"] = self.road_holds
        return out

    def summary_keys(self) -> tuple[str, ...]:
        return (
            "t_end",
            "step_time_us",
            "command_age_p50_ms",
            "command_age_p99_ms",
            "command_age_max_ms",
            "period_error_p50_ms",
            "period_error_p99_ms",
            "period_error_max_ms",
            "deadline_miss_fraction",
            "fallback_steps",
            "road_holds",
        )


def main(argv: Sequence[str] | None = None) -> None:
    sys.exit(run_node(PlantSimulatorNode.NODE_NAME, PlantSimulatorNode, argv, __doc__ or ""))


if __name__ == "__main__":
    main()
