"""``HalfcarNode``, the rclpy node every halfcar_ros node is: parameters, publishers, validated inputs, status, summary.

A node subclass sets :attr:`HalfcarNode.NODE_NAME` and the class flags, builds its publishers and
subscriptions in ``__init__`` and overrides the hooks (``tick``, ``tick_rate_hz``, ``startup_text``,
``summary``, ``summary_keys``); :func:`halfcar_ros.nodes.runner.run_node` drives it.
"""

from __future__ import annotations

import contextlib
import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, ClassVar

from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.subscription import Subscription
from rclpy.timer import Timer
from std_msgs.msg import Float64MultiArray, String

from halfcar_ros.core.params import Params, ParamValue, dump_params_yaml
from halfcar_ros.nodes.codec import MessageRejectedError, codec
from halfcar_ros.nodes.fast_log import fast_logger
from halfcar_ros.nodes.node_counters import Counters, Usage
from halfcar_ros.nodes.parameters import declare_parameters, params_from_node
from halfcar_ros.nodes.polling import Polled, ignore_message
from halfcar_ros.nodes.publisher import Pub
from halfcar_ros.nodes.qos import latched_qos, qos_for, with_depth
from halfcar_ros.nodes.rate_loop import RateLoop
from halfcar_ros.nodes.reports import ERROR, REJECTED, REJOINING, EventLog, event_text, unacknowledged_text
from halfcar_ros.nodes.sim_time import SIM_TIME_TOPIC, SimTimeSetter, sim_time_from_state
from halfcar_ros.topics import LAYOUTS, PARAMETERS_TOPIC, STATUS_TOPIC, FloatArray, TopicLayout

#: Exit codes: a run that ended well; a run that failed; bad input (parameters, files), as argparse uses.
EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2
#: How long a node waits at the end of a run for its last messages to be acknowledged [s].
FINAL_ACK_TIMEOUT_S = 5.0
#: Status events a node publishes at most (a node rejecting every message must not flood the topic).
MAX_STATUS_EVENTS = 10000


class HalfcarNode(Node):
    """Base of the graph's nodes: parameters, counters, status events, summary, done and exit code."""

    NODE_NAME: ClassVar[str] = "halfcar"
    #: lockstep: follow the plant's /clock (every node but the plant).
    USE_SIM_TIME_IN_LOCKSTEP: ClassVar[bool] = True
    #: lockstep sim time set by the node from what it takes (the ``t`` of the states, or ``/clock``
    #: rows it reads itself) instead of rclpy's ``/clock`` subscription
    #: (:func:`~halfcar_ros.nodes.sim_time.sim_time_from_state`).
    SIM_TIME_FROM_INPUTS: ClassVar[bool] = True
    #: publish this node's parameters once on ``topics.PARAMETERS_TOPIC`` (the graph's nodes).
    ANNOUNCES_PARAMETERS: ClassVar[bool] = False

    def __init__(
        self,
        *,
        context: Any = None,
        params_source: str | None = None,
        base_dir: Path | None = None,
        parameter_overrides: list[Parameter] | None = None,
    ) -> None:
        super().__init__(self.NODE_NAME, context=context, parameter_overrides=parameter_overrides)
        declare_parameters(self, self.NODE_NAME)
        source = params_source or f"node '{self.NODE_NAME}' parameters"
        self.params: Params
        self.local_params: dict[str, ParamValue]
        self.params, self.local_params = params_from_node(self, self.NODE_NAME, source, base_dir)
        self.mode = self.params.sim.mode
        self.lockstep = self.mode == "lockstep"
        self.h = self.params.sim.dt
        self.n_steps = self.params.sim.steps
        self.qos = qos_for(self.mode)
        self.counters = Counters()
        self.usage = Usage()
        self.done = False
        self.exit_code = EXIT_OK
        self.error: str | None = None
        #: why this node's participant must be replaced by a new one (:mod:`~halfcar_ros.nodes.peer_probe`), or None
        self.rejoin_reason: str | None = None
        #: whether the runner would still build this node again on a new participant
        self.may_rejoin = True
        #: more entries of the shutdown summary
        self.extra: dict[str, Any] = {}
        #: realtime: the node's wall-clock loop, once it runs
        self.rate_loop: RateLoop | None = None
        #: the node shares its process's loop with others (:mod:`~halfcar_ros.nodes.composed`): it keeps
        #: each wake short (no bursts), since every wake holds up the whole loop
        self.shares_loop = False
        self._pubs: list[Pub] = []
        self._status = self.create_publisher(String, STATUS_TOPIC, 100)
        self._status_sent = 0
        self._events = EventLog(self.NODE_NAME)
        self._last_k: dict[str, int] = {}
        self._poll_node: Node | None = None
        self._pending_sim_t: float | None = None
        self._log = fast_logger(self.get_logger())  # type: ignore[no-untyped-call]
        self._sim_clock: SimTimeSetter | None = None
        if self.lockstep and self.USE_SIM_TIME_IN_LOCKSTEP:
            self.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, True)])
            if self.SIM_TIME_FROM_INPUTS:
                clock = sim_time_from_state(self)
                self._sim_clock = SimTimeSetter(clock) if clock is not None else None
        if self.ANNOUNCES_PARAMETERS:
            self.announce_parameters()

    # -- publishing and subscribing ----------------------------------------------------------
    def log(self, severity: str, message: str) -> None:
        """Log ``message`` at ``severity`` (info, warning, error), cheap enough for the hot paths (``fast_log``)."""
        self._log(severity, message)

    def publisher(self, topic: str, msg_type: Any = Float64MultiArray, depth: int | None = None) -> Pub:
        """A publisher of serialized ``Float64MultiArray`` bytes (``publish_values``) on ``topic``.

        QoS: the graph's, with its history ``depth`` instead if given (a topic not published every step).
        """
        qos = self.qos if depth is None else with_depth(self.qos, depth)
        pub = Pub(self.create_publisher(msg_type, topic, qos), LAYOUTS.get(topic))
        self._pubs.append(pub)
        return pub

    def subscribe(
        self, layout: TopicLayout, callback: Callable[[Any], None], qos: Any = None, values: bool = False
    ) -> Subscription:
        """A raw subscription whose messages are validated, counted, and handed on (QoS: the graph's).

        The callback gets a numpy row, or with ``values`` a tuple of floats (the hot paths).
        """
        on_message = self._message_handler(layout, callback, values)
        return self.create_subscription(
            Float64MultiArray, layout.name, on_message, self.qos if qos is None else qos, raw=True
        )

    def polled_subscription(
        self, layout: TopicLayout, callback: Callable[[Any], None], values: bool = False, qos: Any = None
    ) -> Polled:
        """Like :meth:`subscribe`, but outside the executor: :meth:`Polled.poll` hands on what has arrived."""
        handler = self._message_handler(layout, callback, values, sim_time_per_message=False)
        reader = self.untaken_reader(Float64MultiArray, layout.name, self.qos if qos is None else qos)
        return Polled(reader, handler, self._apply_sim_time)

    def untaken_reader(self, msg_type: Any, topic: str, qos: Any) -> Subscription:
        """A raw subscription outside the executor, read with :func:`~halfcar_ros.nodes.polling.take_messages`.

        It belongs to a helper node (``<node>_poll``, no parameter services, no rosout) that is
        added to no executor; the helper is destroyed with the node.
        """
        if self._poll_node is None:
            self._poll_node = Node(
                f"{self.get_name()}_poll", context=self.context, start_parameter_services=False, enable_rosout=False
            )
        return self._poll_node.create_subscription(msg_type, topic, ignore_message, qos, raw=True)

    def steady_timer(self, period_s: float, callback: Callable[[], object]) -> Timer:
        """A timer on the steady clock: in lockstep a node's own clock is sim time, which moves with the plant."""
        return self.create_timer(period_s, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def destroy_node(self) -> None:
        poll_node, self._poll_node = self._poll_node, None
        if poll_node is not None:
            poll_node.destroy_node()  # type: ignore[no-untyped-call]
        super().destroy_node()  # type: ignore[no-untyped-call]

    def _message_handler(
        self,
        layout: TopicLayout,
        callback: Callable[[Any], None],
        values: bool = False,
        sim_time_per_message: bool = True,
    ) -> Callable[[bytes], None]:
        """The raw-message callback: count, validate, hand on, and (the states) move the sim time.

        A polled subscription (``sim_time_per_message`` False) moves the sim time once per poll,
        to the newest state taken (:meth:`_apply_sim_time`).
        """
        decode = codec(layout).decode_values if values else codec(layout).decode
        clock = self._sim_clock if layout.name == SIM_TIME_TOPIC else None
        counters = self.counters
        usage = self.usage

        def on_message(blob: bytes) -> None:
            counters.msgs_in += 1
            if usage.cpu_first_message is None:
                usage.cpu_first_message = time.process_time()
            try:
                row = decode(blob)
            except MessageRejectedError as exc:
                self.reject(exc.reason, exc.detail)
                return
            callback(row)
            if clock is not None:  # after the callback: the controller's command goes out first
                if sim_time_per_message:
                    clock.set(float(row[0]))
                else:
                    self._pending_sim_t = float(row[0])

        return on_message

    def _apply_sim_time(self) -> None:
        """Set the sim time to the newest state a poll took, if any (see :meth:`_message_handler`)."""
        t, self._pending_sim_t = self._pending_sim_t, None
        if t is not None:
            self.set_sim_time(t)

    def set_sim_time(self, t: float) -> None:
        """lockstep: the node's ROS clock reads ``t`` (a node with ``SIM_TIME_FROM_INPUTS``)."""
        if self._sim_clock is not None:
            self._sim_clock.set(t)

    # -- checks and events -------------------------------------------------------------------
    def accept_index(self, layout: TopicLayout, row: Sequence[float] | FloatArray) -> int | None:
        """The step index of a valid row, or None (rejected) if it is out of order or repeated.

        Indices must increase; in lockstep they must increase by exactly one (first 0), and never
        exceed the run's N.
        """
        k_value = float(row[1])
        k = int(k_value)
        if k != k_value or k < 0 or k > self.n_steps:
            self.reject("bad_index", f"{layout.name}: step index {k_value:g} is not in 0..{self.n_steps}")
            return None
        last = self._last_k.get(layout.name, -1)
        if k == last:
            self.reject("repeated", f"{layout.name}: step {k} received twice")
            return None
        if k < last or (self.lockstep and k != last + 1):
            self.reject("out_of_order", f"{layout.name}: step {k} after step {last}")
            return None
        self._last_k[layout.name] = k
        return k

    def reject(self, reason: str, detail: str) -> None:
        """Count a rejected message, warn (rate limited) and publish a status event."""
        self.counters.reject(reason)
        n = self.counters.rejected[reason]
        if n <= 3 or n % 1000 == 0:
            self.log("warning", f"rejected message ({reason}, #{n}): {detail}")
            self.status(REJECTED, reason=reason, count=n, detail=detail)

    def announce_parameters(self) -> None:
        """Publish this node's effective core parameters on ``PARAMETERS_TOPIC`` (latched; see topics.py)."""
        pub = Pub(self.create_publisher(String, PARAMETERS_TOPIC, latched_qos()))
        self._pubs.append(pub)  # the end of the run waits for its acknowledgement too
        # "role": the node's kind, whatever its name was remapped to (-r __node:=...)
        body = {"node": self.get_name(), "role": self.NODE_NAME, "params_yaml": dump_params_yaml(self.params),
                **self.announcement()}  # fmt: skip
        pub.publish(String(data=json.dumps(body)))

    def announcement(self) -> dict[str, Any]:
        """More fields of this node's ``PARAMETERS_TOPIC`` message (the controller: which law it runs)."""
        return {}

    def status(self, event: str, **fields: Any) -> None:
        """Publish one status event on ``/halfcar/status`` and append it to the node's events file."""
        if self._status_sent >= MAX_STATUS_EVENTS:
            return
        self._status_sent += 1
        text = event_text(self.get_name(), event, fields)
        self._events.write(text)
        with contextlib.suppress(Exception):
            self._status.publish(String(data=text))

    def fail(self, message: str) -> None:
        """End the run with an error (exit code 1)."""
        if self.done:
            return
        self.error = message
        self.exit_code = EXIT_FAILED
        self.log("error", message)
        self.status(ERROR, message=message)
        self.finish()

    def request_rejoin(self, reason: str) -> None:
        """End this node's loop so that the runner rebuilds it on a new participant (``reason``: one line why);
        past the runner's last rejoin, only say so and go on."""
        if self.done:
            return
        if not self.may_rejoin:
            self.log("warning", f"{reason}; still so on the last new participant the process may start: going on")
            return
        self.rejoin_reason = reason
        self.log("warning", f"{reason}; rejoining the graph with a new participant")
        self.status(REJOINING, reason=reason)
        self.finish()

    def finish(self) -> None:
        """Mark the node done (the run loop stops and shuts down)."""
        if not self.done:
            self.done = True
            self.usage.end()

    def flush(self, timeout_s: float = FINAL_ACK_TIMEOUT_S) -> list[str]:
        """Wait until every reliable reader has acknowledged everything published, at most ``timeout_s``
        in all; the topics whose readers had not (empty: all had)."""
        deadline = time.monotonic() + timeout_s
        return [pub.topic for pub in self._pubs if not pub.wait(max(0.0, deadline - time.monotonic()))]

    def final_flush(self, timeout_s: float = FINAL_ACK_TIMEOUT_S) -> None:
        """:meth:`flush` at the node's end: its wait in ``ack_wait_s``; topics a reader had not acknowledged
        in ``unacknowledged``, with one warning line (a reader starved or stopped may never get them)."""
        started = time.monotonic()
        unacknowledged = self.flush(timeout_s)
        self.extra["ack_wait_s"] = waited = round(time.monotonic() - started, 3)
        if unacknowledged:
            self.extra["unacknowledged"] = unacknowledged
            self.log("warning", unacknowledged_text(unacknowledged, waited))

    # -- to be specialised -------------------------------------------------------------------
    def wait_inputs(self) -> Sequence[Subscription]:
        """The subscriptions the node's wait loop wakes it on (:mod:`~halfcar_ros.nodes.wait_loop`); none: timed."""
        return ()

    def wait_timeout_s(self) -> float:
        """The longest the wait loop lets the node wait for its inputs [s]."""
        return 0.05

    def on_wake(self) -> None:
        """Take what has arrived and act on it (the wait loop calls it after every wait)."""

    def tick(self) -> bool:
        """realtime: one period of the node's wall-clock loop; False: not counted (not started)."""
        return False

    def tick_rate_hz(self) -> float | None:
        """realtime: the rate of :meth:`tick`, or None for a purely event-driven node."""
        return None

    def startup_text(self) -> str:
        p = self.params
        return (
            f"start: mode {self.mode}, rate {p.sim.rate_hz:g} Hz (h = {self.h * 1e3:g} ms), "
            f"duration {p.sim.duration:g} s ({self.n_steps} steps), params {p.source}"
        )

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "node": self.NODE_NAME,
            "mode": self.mode,
            "exit_code": self.exit_code,
            "error": self.error,
            "steps": self.n_steps,
            "msgs_in": self.counters.msgs_in,
            "msgs_out": self.counters.msgs_out,
            "rejected": self.counters.rejected_total,
            "rejected_by_reason": dict(self.counters.rejected),
            "deadline_misses": self.counters.deadline_misses,
            "ack_stalls": sum(p.stalls for p in self._pubs),
            "published": {p.topic: p.count for p in self._pubs},
            **self.usage.report(),
            **self.extra,
        }
        if self.rate_loop is not None:
            report = self.rate_loop.stats.report(self.rate_loop.period)
            out.update({key: value for key, value in report.items() if key != "deadline_misses"})
        return out

    def summary_text(self) -> str:
        s = self.summary()
        text = (
            f"summary: steps {s.get('steps_done', s['steps'])}, msgs in {s['msgs_in']}, "
            f"out {s['msgs_out']}, rejected {s['rejected']}, deadline misses {s['deadline_misses']}"
        )
        if s["rejected"]:
            text += f" {s['rejected_by_reason']}"
        for key in self.summary_keys():
            if key in s:
                value = s[key]
                text += f", {key} {value:.6g}" if isinstance(value, float) else f", {key} {value}"
        if s["error"]:
            text += f"; error: {s['error']}"
        return text

    def summary_keys(self) -> tuple[str, ...]:
        return ()
