"""plant_simulator node: integrates the half-car, publishes ``/halfcar/state`` (and ``/clock`` in lockstep).

``ros2 run halfcar_ros plant_simulator --ros-args --params-file config/halfcar.yaml``

All numerics are the core ``PlantRunner`` (fixed-step RK4, cubic Hermite road inside a step), the
same object the offline ``simulate`` loop uses, in the same order, so a lockstep run equals the
offline run to round-off.  Subscribes ``/halfcar/road`` and ``/halfcar/command``.

lockstep protocol (the plant owns time)
---------------------------------------
1. Start-up: wait until ``/halfcar/state`` has ``wait_for_subscribers`` matched subscribers
   (default -1: the controller and the power monitor, in realtime road_profile too; ``run_graph``
   adds the recorder), ``/halfcar/command`` has a publisher and the road's preload has arrived:
   rows 0 .. min(N, :data:`~halfcar_ros.topics.ROAD_PRELOAD_ROWS` - 1) (realtime: row 0), at most
   :data:`STARTUP_TIMEOUT_S`.  A road source that sends no preload
   (bag_player at the recorded speed, a node of one's own) gets :data:`ROAD_PRELOAD_WAIT_S` after
   its row 0; then the plant starts with the rows it has (one log line).
2. Step k: when road row k is there, publish state k; when command k (matched by its ``k``
   field) is there too, ``advance(u_k, road_k)`` to k + 1, and repeat.
3. ``/clock`` = t_k is published at every ``clock_publish_every``-th step (default 25: 40 Hz of sim
   time at 1 kHz), at the final step, and on every watchdog tick (50 ms) while the plant waits for
   a road row.  Nothing in the protocol depends on it: the controller and the power monitor take
   their sim time from the states, and road_profile paces itself on it (it stays
   ``road_profile.LEAD`` rows ahead; the republish while waiting unsticks a road whose ``/clock``
   subscription matched late).  Measured across processes (2 cores), per lockstep step: a
   ``/clock`` every step cost ~50 us, every 10th step ~12 us more than every 25th (road_profile
   wakes for each one); a reader of sim time needs no more than ~40 Hz.
4. End: state N is published (the controller computes no command for it, the power monitor
   answers it), every reader's acknowledgement is awaited, the node exits 0.
5. A command or road row that does not arrive within ``sim.lockstep_timeout`` of the previous
   step ends the run: one error line naming what is missing, exit code 1.

The road rows are *polled* (``polled_subscription``, outside the executor): after publishing
state k, while the command is on its way, the plant takes up to :data:`ROAD_TAKE_PER_STEP` rows
when fewer than :data:`ROAD_AHEAD` are in hand; it takes what has arrived when it needs row k and
does not have it, and, while it waits for one, on a 1 ms steady timer.  After the preload the rows
come in bursts of ``road_profile.BATCH``; delivered one by one they cost the plant an executor wake-up and a
callback each, on the critical path, and taken all at once when row k was missing they stalled
one step in 100 by ~0.9 ms.  No power rows are
subscribed: the power monitor, like the recorder, has ``LOCKSTEP_DEPTH`` states of slack, and
it fails the run loudly if it ever loses one (it never did: it polls every 2 ms).

Commands and road rows are validated (layout label, length, finite values, step index): rejected
ones are counted and never integrated.  Both are taken as tuples of floats
(:meth:`~halfcar_ros.nodes.codec.Codec.decode_values`) and the state goes out from the core's
``state_values``: no numpy on the path from a command to the next state.

realtime
--------
A wall-clock loop at ``sim.rate_hz`` (``RateLoop``: absolute schedule on ``perf_counter``, sleep
and a short busy-wait, see :mod:`halfcar_ros.nodes.rate_loop`).  Tick k: take the road rows that
have arrived (polled, as in lockstep), publish state k (road row k,
or -- if it has not arrived -- the road held at the end of the newest row, counted as
``road_holds``), then advance with the newest command (zero-order hold).  The command's *age* at
tick k is ``t_k - t_cmd`` where ``t_cmd`` is the ``t`` field of the command (the time of the
state it was computed from; before any command, t_cmd = 0), so in normal operation it is one
period.  While the age exceeds ``sim.command_timeout`` the plant applies u = 0 (passive fallback).
State k's ``command_age`` and ``passive_fallback`` describe the command applied over the step
that ended at t_k, like its ``u_f, u_r``.  Fallback windows, age percentiles and deadline misses are
in the shutdown summary.  By default (``sched_fifo_priority`` -1) the plant runs under SCHED_FIFO
50 in realtime where permitted: most deadline misses were scheduling latency on a busy machine
(see :class:`~halfcar_ros.nodes.rate_loop.RateLoop`; the controller takes 49);
``sched_fifo_priority:=0`` turns it off.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from halfcar_ros.core.plant import PlantDivergedError, PlantRunner
from halfcar_ros.nodes.base import HalfcarNode
from halfcar_ros.nodes.qos import LOCKSTEP_DEPTH
from halfcar_ros.nodes.reports import FALLBACK_END, FALLBACK_START, PROGRESS, STARTED
from halfcar_ros.nodes.runner import run_node
from halfcar_ros.topics import CLOCK_TOPIC, COMMAND, ROAD, ROAD_PRELOAD_ROWS, STATE, encode_clock

#: A validated ROAD or COMMAND row as Python floats (``Codec.decode_values``).
Row = tuple[float, ...]

#: lockstep and realtime: how long the plant waits for its peers (subscribers, the road's first rows,
#: a command publisher) before step 0 [s]; process start-up and discovery on a loaded machine take seconds.
STARTUP_TIMEOUT_S = 60.0
#: Before the start, the plant says what it is still waiting for every this many seconds.
WAITING_REPORT_S = 5.0
#: lockstep: period of the steady timer that polls the road while the plant waits for a row [s].
ROAD_WAIT_POLL_S = 0.001
#: lockstep start-up: how long after road row 0 the plant waits for the rest of the preload before
#: it starts with the rows it has [s].  road_profile's 8000 rows arrive within ~0.2-0.5 s.
ROAD_PRELOAD_WAIT_S = 2.0
#: lockstep: road rows taken after each state while the command is on its way, when fewer than
#: ROAD_AHEAD rows are in hand (taking a whole burst of rows at once stalled one step in 100 by ~1 ms).
ROAD_TAKE_PER_STEP = 3
ROAD_AHEAD = 20


class PlantSimulatorNode(HalfcarNode):
    """The plant: owns time in lockstep, a precise wall-clock loop in realtime."""

    NODE_NAME = "plant_simulator"
    ANNOUNCES_PARAMETERS = True
    USE_SIM_TIME_IN_LOCKSTEP = False
    BUSY_WAIT_S = 0.0003

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        from rosgraph_msgs.msg import Clock

        self.runner = PlantRunner(self.params)
        wait_for = int(self.local_params.get("wait_for_subscribers", -1))
        self.wait_for_subscribers = wait_for if wait_for >= 0 else (2 if self.lockstep else 3)
        # lockstep: the step of the last preloaded road row (all rows 0..this are in hand before state 0)
        self.road_preload_last = min(self.n_steps, ROAD_PRELOAD_ROWS - 1) if self.lockstep else 0
        self.road_first_seen: float | None = None
        self.road_preload_short = False
        self.clock_every = int(self.local_params["clock_publish_every"])
        self.state_pub = self.publisher(STATE.name)
        self.clock_pub = self.publisher(CLOCK_TOPIC, Clock) if self.lockstep else None
        self.road_rows: dict[int, Row] = {}
        self.last_road: Row | None = None
        self.command: Row | None = None  # lockstep: command of the current step; realtime: newest
        self.state_published = False
        self.started = False
        self.wall_start_wait = time.monotonic()
        self._next_waiting_report = WAITING_REPORT_S
        self.last_progress = time.monotonic()
        self.road_sub = self.polled_subscription(ROAD, self.on_road, values=True)
        self.command_sub = self.subscribe(COMMAND, self.on_command, values=True)
        self.road_wait_timer: Any = None
        # realtime bookkeeping
        self.applied_age = 0.0
        self.applied_fallback = 0.0
        self.ages = np.full(self.n_steps + 1, 0.0)  # preallocated and written (not calloc): flat RSS in long runs
        self.fallback_steps = 0
        self.fallback_windows: list[list[float]] = []  # [start, end] [s], the first 1000 episodes
        self.fallback_episodes = 0
        self.road_holds = 0
        self.steps_done = 0
        self.step_wall_s = 0.0
        self.wall_first_state: float | None = None
        self.wall_preload_end: float | None = None
        self._next_progress = 1.0
        if self.lockstep:
            self.watchdog = self.create_timer(0.05, self.on_watchdog)

    # -- messages ----------------------------------------------------------------------------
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
        k_value = row[1]
        k = int(k_value)
        if self.lockstep:
            current = self.runner.k
            if k != k_value or k != current or not self.state_published or self.command is not None:
                reason = "repeated" if (k < current or (k == current and self.command is not None)) else "out_of_order"
                self.reject(reason, f"{COMMAND.name}: command for step {k_value:g} while the plant waits for {current}")
                return
            self.command = row
            self.pump()
        else:
            if self.accept_index(COMMAND, row) is None:
                return
            self.command = row

    # -- lockstep ----------------------------------------------------------------------------
    def peers_ready(self) -> bool:
        """lockstep start-up condition (see the module docstring)."""
        return (
            self.state_pub.publisher.get_subscription_count() >= self.wait_for_subscribers
            and self.command_sub.get_publisher_count() >= 1
            and self.road_ready()
        )

    def road_ready(self) -> bool:
        """The road rows to start with: the preload (rows 0 .. ``road_preload_last``), or row 0 and
        :data:`ROAD_PRELOAD_WAIT_S` of waiting for the rest (a road source that sends no preload,
        e.g. ``bag_player`` at the recorded speed, or a user's own node that paces on ``/clock``)."""
        if self.have_road(self.road_preload_last):
            return True
        if 0 not in self.road_rows:
            return False
        now = time.monotonic()
        if self.road_first_seen is None:
            self.road_first_seen = now
        if now - self.road_first_seen < ROAD_PRELOAD_WAIT_S:
            return False
        if not self.road_preload_short:
            self.road_preload_short = True
            self.log(
                "info",
                f"starting with road rows 0..{max(self.road_rows)} of the preload 0..{self.road_preload_last} "
                f"({ROAD_PRELOAD_WAIT_S:g} s after row 0; the road source sends no preload)",
            )
        return True

    def report_waiting(self, now: float, mode: str) -> None:
        """Before the start: every :data:`WAITING_REPORT_S` one line saying what is missing; the
        error after :data:`STARTUP_TIMEOUT_S`."""
        waited = now - self.wall_start_wait
        if waited > STARTUP_TIMEOUT_S:
            self.fail(f"{mode} start-up: waited {STARTUP_TIMEOUT_S:g} s for {self.waiting_for()}")
        elif waited >= self._next_waiting_report:
            self._next_waiting_report += WAITING_REPORT_S
            self.log(
                "info",
                f"waiting {waited:.0f} s for {self.waiting_for()} (gives up after {STARTUP_TIMEOUT_S:g} s)",
            )

    def waiting_for(self) -> str:
        missing = []
        have = self.state_pub.publisher.get_subscription_count()
        if have < self.wait_for_subscribers:
            missing.append(f"{self.wait_for_subscribers} subscribers of {STATE.name} (have {have})")
        if self.command_sub.get_publisher_count() < 1:
            missing.append(f"a publisher of {COMMAND.name} (is the controller running?)")
        if not self.have_road(0):
            missing.append(f"road row 0 on {ROAD.name} (is road_profile running?)")
        return ", ".join(missing) or "nothing"

    def have_road(self, k: int) -> bool:
        """Whether road row k is there, after taking the rows that have arrived if it was not."""
        if k not in self.road_rows:
            self.road_sub.poll()
        return k in self.road_rows

    def pump(self) -> None:
        """Advance as far as the received road rows and commands allow."""
        if self.done:
            return
        if not self.started:
            if not self.peers_ready():
                return
            self.start()
        runner = self.runner
        while True:
            k = runner.k
            if not self.state_published:
                if not self.have_road(k):
                    self.wait_for_road()
                    return
                self.publish_state(self.road_rows[k], 0.0, 0.0)
                self.last_progress = time.monotonic()
                if k >= self.n_steps:
                    self.finish()
                    return
            command = self.command
            if command is None:
                if len(self.road_rows) < ROAD_AHEAD:
                    self.road_sub.poll(ROAD_TAKE_PER_STEP)  # while the command is on its way
                return
            road = self.road_rows.pop(k)
            started = time.perf_counter()
            try:
                runner.advance_values(command[2], command[3], road)
            except PlantDivergedError as exc:
                self.fail(str(exc))
                return
            self.step_wall_s += time.perf_counter() - started
            self.command = None
            self.state_published = False
            self.steps_done += 1
            if self.steps_done == self.road_preload_last + 1:
                self.wall_preload_end = time.monotonic()  # the next step needs the first row beyond the preload

    def wait_for_road(self) -> None:
        """lockstep: poll the road every :data:`ROAD_WAIT_POLL_S` until the row of the current step is there."""
        if self.road_wait_timer is None:
            self.road_wait_timer = self.steady_timer(ROAD_WAIT_POLL_S, self.on_road_wait)
        elif self.road_wait_timer.is_canceled():
            self.road_wait_timer.reset()

    def on_road_wait(self) -> None:
        if self.done or self.state_published or self.have_road(self.runner.k):
            self.road_wait_timer.cancel()
            if not self.done:
                self.pump()

    def start(self) -> None:
        self.started = True
        waited = time.monotonic() - self.wall_start_wait
        self.wall_first_state = time.monotonic()
        self.log(
            "info",
            f"peers present after {waited:.2f} s ({self.state_pub.publisher.get_subscription_count()} "
            f"subscribers of {STATE.name}); starting",
        )
        self.status(STARTED, waited_s=waited)
        self._next_progress = 1.0

    def publish_state(self, road: Row, age: float, fallback: float) -> None:
        runner = self.runner
        t = runner.t
        # first: it is on the critical path (plant -> controller -> plant)
        self.state_pub.publish_values(runner.state_values(road, age, fallback))
        self.counters.msgs_out += 1
        if self.clock_pub is not None and (runner.k % self.clock_every == 0 or runner.k >= self.n_steps):
            self.publish_clock()
        self.state_published = True
        if t + 1e-12 >= self._next_progress:
            self.log("info", f"progress t = {t:.3f} / {self.params.sim.duration:g} s")
            self.status(PROGRESS, t=t)
            self._next_progress += 1.0

    def publish_clock(self) -> None:
        """lockstep: ``/clock`` = the current t_k."""
        assert self.clock_pub is not None
        self.clock_pub.publish(encode_clock(self.runner.t))
        self.counters.msgs_out += 1

    def on_watchdog(self) -> None:
        if self.done:
            return
        now = time.monotonic()
        if not self.started:
            self.pump()
            if not self.started:
                self.report_waiting(now, "lockstep")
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
        if not self.started:
            if self.peers_ready():
                # step 0 in the next period: the start's logging and status message took 1.8 ms of
                # this one, which made the first counted tick a deadline miss in every run
                self.start()
            else:
                self.report_waiting(time.monotonic(), "realtime")
            return False
        runner = self.runner
        k = runner.k
        t = runner.t
        self.road_sub.poll()
        road = self.road_rows.pop(k, None)
        for old in [j for j in self.road_rows if j < k]:
            del self.road_rows[old]
        if road is None:
            road = self.held_road(k)
            self.road_holds += 1
        self.last_road = road
        self.publish_state(road, self.applied_age, self.applied_fallback)
        if k >= self.n_steps:
            self.finish()
            return True
        command = self.command
        age = t - (command[0] if command is not None else 0.0)
        fallback = age > self.params.sim.command_timeout
        try:
            if fallback or command is None:
                runner.advance_values(0.0, 0.0, road)
            else:
                runner.advance_values(command[2], command[3], road)
        except PlantDivergedError as exc:
            self.fail(str(exc))
            return True
        self.ages[k] = age
        if fallback:
            self.fallback_steps += 1
            if not self.applied_fallback:
                self.fallback_episodes += 1
                if len(self.fallback_windows) < 1000:
                    self.fallback_windows.append([t, t + self.h])
                self.log("warning", f"passive fallback at t = {t:.3f} s: command age {age * 1e3:.1f} ms")
                self.status(FALLBACK_START, t=t, age=age)
            elif self.fallback_windows and len(self.fallback_windows) == self.fallback_episodes:
                self.fallback_windows[-1][1] = t + self.h
        elif self.applied_fallback:
            self.log("info", f"command back at t = {t:.3f} s (age {age * 1e3:.2f} ms)")
            self.status(FALLBACK_END, t=t, age=age)
        self.applied_age = age
        self.applied_fallback = 1.0 if fallback else 0.0
        self.steps_done += 1
        return True

    def held_road(self, k: int) -> Row:
        """The road held at the end of the newest row received, as the ROAD row of step k."""
        end = tuple(self.last_road[6:10]) if self.last_road is not None else (0.0, 0.0, 0.0, 0.0)
        return (k * self.h, float(k), *end, *end)

    def tick_rate_hz(self) -> float | None:
        return self.params.sim.rate_hz

    # -- reporting ---------------------------------------------------------------------------
    def startup_text(self) -> str:
        s = self.params.sim
        extra = (
            f"; lockstep_timeout {s.lockstep_timeout:g} s, waits for {self.wait_for_subscribers} state subscribers"
            if self.lockstep
            else f"; command_timeout {s.command_timeout * 1e3:g} ms"
        )
        return super().startup_text() + f"; RK4 substeps {s.substeps}, u_max {self.params.vehicle.u_max:g} N" + extra

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = super().summary()
        out["steps_done"] = self.steps_done
        out["t_end"] = self.runner.t
        if self.wall_first_state is not None and self.steps_done:
            end = self.usage.wall_finished if self.usage.wall_finished is not None else time.monotonic()
            out["step_time_us"] = 1e6 * (end - self.wall_first_state) / self.steps_done
            out["advance_us_mean"] = 1e6 * self.step_wall_s / self.steps_done if self.lockstep else None
            if self.wall_preload_end is not None and self.steps_done > self.road_preload_last + 1:
                # the two phases of a run longer than the preload (road bursts only in the second)
                preloaded = self.road_preload_last + 1
                out["step_time_us_preloaded"] = 1e6 * (self.wall_preload_end - self.wall_first_state) / preloaded
                out["step_time_us_beyond_preload"] = 1e6 * (end - self.wall_preload_end) / (self.steps_done - preloaded)
        if not self.lockstep:
            ages = self.ages[: max(self.steps_done, 1)]
            out["command_age_p50_ms"] = float(np.percentile(ages, 50) * 1e3)
            out["command_age_p99_ms"] = float(np.percentile(ages, 99) * 1e3)
            out["command_age_max_ms"] = float(ages.max() * 1e3)
            out["fallback_steps"] = self.fallback_steps
            out["fallback_episodes"] = self.fallback_episodes
            out["fallback_windows"] = self.fallback_windows[:100]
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
