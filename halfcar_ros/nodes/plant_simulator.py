"""plant_simulator node: integrates the half-car, publishes ``/halfcar/state`` (and ``/clock`` in lockstep).

``ros2 run halfcar_ros plant_simulator --ros-args --params-file config/halfcar.yaml``

All numerics are the core ``PlantRunner`` (fixed-step RK4, cubic Hermite road inside a step), the
same object the offline ``simulate`` loop uses, in the same order, so a lockstep run equals the
offline run to round-off.  Subscribes ``/halfcar/road`` and ``/halfcar/command``.

lockstep protocol (the plant owns time)
---------------------------------------
1. Start-up: wait until ``/halfcar/state`` has ``wait_for_subscribers`` matched subscribers
   (default 3: road_profile, controller and power_monitor; ``run_graph`` adds the recorder), ``/halfcar/command``
   has a publisher and road row 0 has arrived (at most :data:`~halfcar_ros.nodes.common.STARTUP_TIMEOUT_S`).
2. Step k: when road row k is there, publish state k and ``/clock`` = t_k; when command k (matched
   by its ``k`` field) is there too -- and, if a power monitor was present at start, its power
   row k - :data:`POWER_LAG` (flow control: the power monitor can never fall so far behind that a
   state leaves the writer's history, yet it stays off the critical path) -- ``advance(u_k,
   road_k)`` to k + 1, and repeat.

   The power rows of the flow control are *polled*, not delivered: their subscription belongs to
   a helper node (``plant_simulator_power_gate``) that is in no executor, and the plant takes
   what has arrived every :data:`POWER_POLL_STEPS` steps, when the gate blocks, and on the
   watchdog tick (every 50 ms).  A delivered row cost the plant an executor wake-up per step
   (measured across processes: plant CPU 380 -> 300 us per step, step time -10..20 %
   without it); a take in a loop costs a few microseconds per row.
3. End: state N is published (the others stop on k = N: the controller computes no command for it,
   the power monitor answers it, the road stops), every reader's acknowledgement is awaited, the
   node exits 0.
4. A command or road row that does not arrive within ``sim.lockstep_timeout`` of the previous
   step ends the run: one error line naming what is missing, exit code 1.

Commands and road rows are validated (layout label, length, finite values, step index): rejected
ones are counted and never integrated.

realtime
--------
A wall-clock loop at ``sim.rate_hz`` (``RateLoop``: absolute schedule on ``perf_counter``, sleep
and a short busy-wait, see :mod:`halfcar_ros.nodes.common`).  Tick k: publish state k (road row k,
or -- if it has not arrived -- the road held at the end of the newest row, counted as
``road_holds``), then advance with the newest command (zero-order hold).  The command's *age* at
tick k is ``t_k - t_cmd`` where ``t_cmd`` is the ``t`` field of the command (the time of the
state it was computed from; before any command, t_cmd = 0), so in normal operation it is one
period.  While the age exceeds ``sim.command_timeout`` the plant applies u = 0 (passive fallback).
State k's ``command_age`` and ``passive_fallback`` describe the command applied over the step
that ended at t_k, like its ``u_f, u_r``.  Fallback windows, age percentiles and deadline misses are
in the shutdown summary.  By default (``sched_fifo_priority`` -1) the plant runs under SCHED_FIFO
50 in realtime where permitted: most deadline misses were scheduling latency on a busy machine
(see :class:`~halfcar_ros.nodes.common.RateLoop`; the controller takes 49);
``sched_fifo_priority:=0`` turns it off.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from halfcar_ros.core.plant import PlantRunner
from halfcar_ros.nodes.common import (
    LOCKSTEP_DEPTH,
    STARTUP_TIMEOUT_S,
    MessageRejectedError,
    codec,
    make_node_class,
    run_node,
)
from halfcar_ros.topics import CLOCK_TOPIC, COMMAND, POWER, ROAD, STATE, FloatArray, encode_clock

HalfcarNode = make_node_class()

_ZERO = np.zeros(2, dtype=np.float64)
#: lockstep flow control: how many steps the power monitor may lag behind the plant (<< QoS depth).
POWER_LAG = 100
#: lockstep: the received power rows are taken every this many steps (< POWER_LAG).
POWER_POLL_STEPS = 25


class PlantSimulatorNode(HalfcarNode):  # type: ignore[misc, valid-type]
    """The plant: owns time in lockstep, a precise wall-clock loop in realtime."""

    NODE_NAME = "plant_simulator"
    USE_SIM_TIME_IN_LOCKSTEP = False
    BUSY_WAIT_S = 0.0003

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        from rosgraph_msgs.msg import Clock

        self.runner = PlantRunner(self.params)
        self.wait_for_subscribers = int(self.local_params.get("wait_for_subscribers", 3))
        self.state_pub = self.publisher(STATE.name)
        self.clock_pub = self.publisher(CLOCK_TOPIC, Clock) if self.lockstep else None
        self.road_rows: dict[int, FloatArray] = {}
        self.last_road: FloatArray | None = None
        self.command: FloatArray | None = None  # lockstep: command of the current step; realtime: newest
        self.state_published = False
        self.started = False
        self.wall_start_wait = time.monotonic()
        self.last_progress = time.monotonic()
        self.road_sub = self.subscribe(ROAD, self.on_road)
        self.command_sub = self.subscribe(COMMAND, self.on_command)
        # lockstep flow control: when a power monitor is present at start, step k + 1 also waits
        # for its power row k - POWER_LAG, so it can never fall behind (and lose a state from the
        # history).  Polled from a helper node outside the executor (see the module docstring).
        self._gate_node: Any = None
        self.power_sub: Any = None
        if self.lockstep:
            from rclpy.node import Node
            from std_msgs.msg import Float64MultiArray

            self._gate_node = Node(
                f"{self.NODE_NAME}_power_gate",
                context=self.context,
                start_parameter_services=False,
                enable_rosout=False,
            )
            self.power_sub = self._gate_node.create_subscription(
                Float64MultiArray, POWER.name, _ignore, self.qos, raw=True
            )
        self._power_decode = codec(POWER).decode
        self.gate_power = False
        self.power_k = -1
        self._power_gating_allowed = os.environ.get("HALFCAR_NO_POWER_GATING") != "1"  # benchmark switch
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
        self._next_progress = 1.0
        if self.lockstep:
            self.watchdog = self.create_timer(0.05, self.on_watchdog)

    # -- messages ----------------------------------------------------------------------------
    def on_road(self, row: FloatArray) -> None:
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
        if self.lockstep:
            self.pump()

    def on_command(self, row: FloatArray) -> None:
        k_value = float(row[1])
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

    def on_power(self, row: FloatArray) -> None:
        k = self.accept_index(POWER, row)
        if k is None:
            return
        self.power_k = k

    def poll_power(self) -> None:
        """Take every power row received so far (validated and counted like a delivered message)."""
        sub = self.power_sub
        if sub is None:
            return
        handle = sub.handle
        decode = self._power_decode
        while True:
            try:
                with handle:
                    info = handle.take_message(sub.msg_type, True)
            except Exception:  # the subscription is gone or the context shut down
                return
            if info is None:
                return
            self.counters.msgs_in += 1
            try:
                row = decode(info[0])
            except MessageRejectedError as exc:
                self.reject(exc.reason, exc.detail)
                continue
            self.on_power(row)

    # -- lockstep ----------------------------------------------------------------------------
    def peers_ready(self) -> bool:
        """lockstep start-up condition (see the module docstring)."""
        return (
            self.state_pub.publisher.get_subscription_count() >= self.wait_for_subscribers
            and self.command_sub.get_publisher_count() >= 1
            and 0 in self.road_rows
        )

    def waiting_for(self) -> str:
        missing = []
        have = self.state_pub.publisher.get_subscription_count()
        if have < self.wait_for_subscribers:
            missing.append(f"{self.wait_for_subscribers} subscribers of {STATE.name} (have {have})")
        if self.command_sub.get_publisher_count() < 1:
            missing.append(f"a publisher of {COMMAND.name} (is the controller running?)")
        if 0 not in self.road_rows:
            missing.append(f"road row 0 on {ROAD.name} (is road_profile running?)")
        return ", ".join(missing) or "nothing"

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
                road = self.road_rows.get(k)
                if road is None:
                    return
                self.publish_state(road, 0.0, 0.0)
                self.last_progress = time.monotonic()
                if k >= self.n_steps:
                    self.finish()
                    return
            command = self.command
            if command is None:
                return
            if self.gate_power and (k % POWER_POLL_STEPS == 0 or self.power_k < k - POWER_LAG):
                self.poll_power()
                if self.power_k < k - POWER_LAG:
                    return
            road = self.road_rows.pop(k)
            started = time.perf_counter()
            runner.advance(command[2:4], road)
            self.step_wall_s += time.perf_counter() - started
            self.command = None
            self.state_published = False
            self.steps_done += 1

    def start(self) -> None:
        self.started = True
        if self.power_sub is not None:
            self.gate_power = self._power_gating_allowed and self.power_sub.get_publisher_count() >= 1
        waited = time.monotonic() - self.wall_start_wait
        self.wall_first_state = time.monotonic()
        self.get_logger().info(
            f"peers present after {waited:.2f} s ({self.state_pub.publisher.get_subscription_count()} "
            f"subscribers of {STATE.name}, power gating {'on' if self.gate_power else 'off'}); starting"
        )
        self.status("started", waited_s=waited)
        self._next_progress = 1.0

    def publish_state(self, road: FloatArray, age: float, fallback: float) -> None:
        runner = self.runner
        t = runner.t
        row = runner.state_row(road, command_age=age, passive_fallback=fallback)
        self.state_pub.publish_row(row)  # first: it is on the critical path (plant -> controller -> plant)
        self.counters.msgs_out += 1
        if self.clock_pub is not None:
            self.clock_pub.publish(encode_clock(t))
            self.counters.msgs_out += 1
        self.state_published = True
        if t + 1e-12 >= self._next_progress:
            self.get_logger().info(f"progress t = {t:.3f} / {self.params.sim.duration:g} s")
            self._next_progress += 1.0

    def on_watchdog(self) -> None:
        if self.done:
            return
        now = time.monotonic()
        if not self.started:
            self.pump()
            if not self.started and now - self.wall_start_wait > STARTUP_TIMEOUT_S:
                self.fail(f"lockstep start-up: waited {STARTUP_TIMEOUT_S:g} s for {self.waiting_for()}")
            return
        if self.gate_power and self.command is not None:
            self.pump()  # blocked on the power gate: poll_power takes what has arrived
        if now - self.last_progress > self.params.sim.lockstep_timeout:
            k = self.runner.k
            if not self.state_published:
                what = f"road row {k} on {ROAD.name} (is road_profile running?)"
            elif self.command is None:
                what = f"the command of step {k} on {COMMAND.name} (is the controller running?)"
            else:
                what = f"the power row of step {k - POWER_LAG} on {POWER.name} (is power_monitor running?)"
            self.fail(
                f"lockstep timeout: no {what} within sim.lockstep_timeout = {self.params.sim.lockstep_timeout:g} s "
                f"(t = {self.runner.t:.4f} s, step {k} of {self.n_steps})"
            )

    # -- realtime ----------------------------------------------------------------------------
    def tick(self) -> bool:
        if self.done:
            return False
        if not self.started:
            if not self.peers_ready():
                if time.monotonic() - self.wall_start_wait > STARTUP_TIMEOUT_S:
                    self.fail(f"realtime start-up: waited {STARTUP_TIMEOUT_S:g} s for {self.waiting_for()}")
                return False
            self.start()
        runner = self.runner
        k = runner.k
        t = runner.t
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
        age = t - (float(command[0]) if command is not None else 0.0)
        fallback = age > self.params.sim.command_timeout
        u = _ZERO if (fallback or command is None) else command[2:4]
        runner.advance(u, road)
        self.ages[k] = age
        if fallback:
            self.fallback_steps += 1
            if not self.applied_fallback:
                self.fallback_episodes += 1
                if len(self.fallback_windows) < 1000:
                    self.fallback_windows.append([t, t + self.h])
                self.get_logger().warning(f"passive fallback at t = {t:.3f} s: command age {age * 1e3:.1f} ms")
                self.status("fallback_start", t=t, age=age)
            elif self.fallback_windows and len(self.fallback_windows) == self.fallback_episodes:
                self.fallback_windows[-1][1] = t + self.h
        elif self.applied_fallback:
            self.get_logger().info(f"command back at t = {t:.3f} s (age {age * 1e3:.2f} ms)")
            self.status("fallback_end", t=t, age=age)
        self.applied_age = age
        self.applied_fallback = 1.0 if fallback else 0.0
        self.steps_done += 1
        return True

    def held_road(self, k: int) -> FloatArray:
        """The road held at the end of the newest row received, as the ROAD row of step k."""
        row = np.zeros(ROAD.size, dtype=np.float64)
        row[0] = k * self.h
        row[1] = float(k)
        if self.last_road is not None:
            end = self.last_road[6:10]
            row[2:6] = end
            row[6:10] = end
        return row

    def tick_rate_hz(self) -> float | None:
        return self.params.sim.rate_hz

    def destroy_node(self) -> None:
        if self._gate_node is not None:
            gate, self._gate_node, self.power_sub = self._gate_node, None, None
            gate.destroy_node()
        super().destroy_node()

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
            end = self.wall_finished if self.wall_finished is not None else time.monotonic()
            out["step_time_us"] = 1e6 * (end - self.wall_first_state) / self.steps_done
            out["advance_us_mean"] = 1e6 * self.step_wall_s / self.steps_done if self.lockstep else None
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


def _ignore(_blob: bytes) -> None:
    """Callback of the polled power subscription (never called: its node is in no executor)."""


def main(argv: Sequence[str] | None = None) -> None:
    sys.exit(run_node(PlantSimulatorNode.NODE_NAME, PlantSimulatorNode, argv, __doc__ or ""))


if __name__ == "__main__":
    main()
