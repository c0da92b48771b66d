"""recorder node: records topics through raw (serialized) subscriptions into a rosbag2 MCAP bag.

``ros2 run halfcar_ros recorder --ros-args --params-file config/halfcar.yaml -p output:=runs/live``

Every ``/halfcar/*`` topic and ``/clock`` (or ``topics``): the graph's topics with the graph's QoS,
others as they appear, with a QoS adapted to their publishers.  The graph's own readers of a topic
match its writer first (``reader_order``: a writer delivers in the order it matched its readers),
and ``/halfcar/state`` comes last (``state_last``: the plant starts only once every other writer
has matched the recorder).  The messages are taken every ``take_period`` (no callback per
message) and written as received, CDR bytes untouched, stamped with the receive time, in order of
reception; the step index of the every-step topics is checked as they are written
(:mod:`~halfcar_ros.bag.continuity`: ``step_gaps`` in the summary).  The open chunk is flushed
every ``flush_interval``, so a SIGKILL loses at most that much (``bag_repair``); SIGINT / SIGTERM
record what is still queued and close the bag.  ``custom_data`` names the nodes seen publishing
``/halfcar/command`` too (:mod:`~halfcar_ros.nodes.command_publishers`), updated as they appear.
``output`` must not exist.  The format and every parameter: doc/recording-and-analysis.md and
doc/parameters.md.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from halfcar_ros.bag.continuity import StepContinuity
from halfcar_ros.bag.metadata import KEY_COMMAND_PUBLISHERS, QosProfile, publishers_text, run_custom_data
from halfcar_ros.bag.metadata import Duration as QosDuration
from halfcar_ros.bag.writer import BagError, BagWriter
from halfcar_ros.core.params import ParamError, dump_params_yaml
from halfcar_ros.nodes.base import HalfcarNode
from halfcar_ros.nodes.command_publishers import PublisherLog
from halfcar_ros.nodes.message_types import message_class
from halfcar_ros.nodes.polling import take_messages
from halfcar_ros.nodes.qos import latched_qos, qos_for
from halfcar_ros.nodes.reader_order import FIRST_READERS, ReaderOrderGate
from halfcar_ros.nodes.reports import RECORDING
from halfcar_ros.nodes.runner import run_node
from halfcar_ros.nodes.wait_loop import Every
from halfcar_ros.topics import (
    CLOCK_TOPIC,
    CLOCK_TYPE,
    FLOAT64_MULTI_ARRAY,
    LAYOUTS,
    PARAMETERS_TOPIC,
    STATE,
    STRING_TYPE,
)

#: How often the pending topics' gates are looked at [s].
GATE_PERIOD_S = 0.02
DEFAULT_PREFIX = "/halfcar/"
#: Types of the graph's own topics, known before any publisher appears.
KNOWN_TYPES: dict[str, str] = {**dict.fromkeys(LAYOUTS, FLOAT64_MULTI_ARRAY), CLOCK_TOPIC: CLOCK_TYPE}
#: reader_order: the readers the recorder's /halfcar/state reader comes after (the other observer too).
STATE_FIRST_READERS = (*FIRST_READERS[STATE.name], "power_monitor")


def _duration(value: Any) -> QosDuration:
    ns = int(getattr(value, "nanoseconds", 0))
    return QosDuration(ns // 1_000_000_000, ns % 1_000_000_000)


def qos_from_rclpy(profile: Any) -> QosProfile:
    """An rclpy ``QoSProfile`` (as ``get_publishers_info_by_topic`` reports it) as a bag QoS profile."""

    def name(policy: Any, default: str) -> str:
        text = str(getattr(policy, "name", default)).lower()
        return text if text else default

    try:
        return QosProfile(
            history=name(profile.history, "keep_last"),
            depth=int(profile.depth),
            reliability=name(profile.reliability, "reliable"),
            durability=name(profile.durability, "volatile"),
            deadline=_duration(profile.deadline),
            lifespan=_duration(profile.lifespan),
            liveliness=name(profile.liveliness, "automatic"),
            liveliness_lease_duration=_duration(profile.liveliness_lease_duration),
            avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
        )
    except ValueError:  # a policy name this rmw reports that rosbag2 does not know
        return QosProfile()


class RecorderNode(HalfcarNode):
    """Raw subscriptions -> :class:`BagWriter`."""

    NODE_NAME = "recorder"
    USE_SIM_TIME_IN_LOCKSTEP = False  # receive times on the wall clock, as rosbag2 records them

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        local = self.local_params
        output = str(local.get("output") or "") or time.strftime("rosbag2_%Y_%m_%d-%H_%M_%S")
        listed = [t.strip() for t in str(local.get("topics") or "").split(",") if t.strip()]
        bad = [t for t in listed if not t.startswith("/")]
        if bad:
            raise ParamError(self.params.source, "topics", f"got {bad[0]!r}; allowed: absolute topic names")
        self.explicit_topics = listed or None
        self.flush_interval = float(local.get("flush_interval", 1.0))
        p = self.params
        custom = run_custom_data(
            params_yaml=dump_params_yaml(p),
            controller=p.controller.algorithm,
            mode=p.sim.mode,
            road=p.road.type,
            extra={KEY_COMMAND_PUBLISHERS: publishers_text([])},
        )
        self.command_publishers = PublisherLog(self)
        try:
            self.bag: BagWriter | None = BagWriter(
                output,
                custom_data=custom,
                flush_interval=self.flush_interval,
                compression=str(local.get("compression") or "none"),
            )
        except BagError as exc:
            raise ParamError(exc.source, "output", exc.message) from None
        self.output = Path(output)
        self.counts: dict[str, int] = {}
        self._subs: dict[str, Any] = {}
        self._last_stamp: dict[str, int] = {}
        self._types: dict[str, str] = {}
        self._added: set[str] = set()
        self.state_last = bool(local.get("state_last", True)) and self.wants(STATE.name)
        self.match_timeout = float(local.get("match_timeout", 10.0))
        reader_order = bool(local.get("reader_order", True))
        #: graph topics subscribed later: after their first readers (reader_order), the states last (state_last)
        self._pending: dict[str, ReaderOrderGate | None] = {}
        for topic, msgtype in KNOWN_TYPES.items():
            if not self.wants(topic):
                continue
            if topic == STATE.name and (self.state_last or reader_order):
                self._pending[topic] = ReaderOrderGate(self, topic, STATE_FIRST_READERS) if reader_order else None
            elif reader_order and topic in FIRST_READERS:
                self._pending[topic] = ReaderOrderGate(self, topic)
            else:
                self._subscribe(topic, msgtype, qos_for(self.mode))
        if self.wants(PARAMETERS_TOPIC):
            # at start, transient local: each node's one message, however late this recorder matches it
            # one sample per writer; the reader keeps many: several nodes' samples can arrive between two takes
            self._subscribe(PARAMETERS_TOPIC, STRING_TYPE, latched_qos(depth=100))
        self.continuity = StepContinuity()
        self.discover()
        self._gate_started = time.monotonic()
        self._gates = Every(GATE_PERIOD_S)
        self._flushes = Every(min(0.25, self.flush_interval / 2))
        self._takes = Every(float(local.get("take_period", 0.01)))
        self._discoveries = Every(float(local.get("discovery_period", 0.5)))
        self.status(RECORDING, bag=str(self.output))

    # -- the loop's hooks --------------------------------------------------------------------
    def wait_timeout_s(self) -> float:
        return min(self._takes.period_s, GATE_PERIOD_S if self._pending else 1.0)

    def on_wake(self) -> None:
        """The recorder's periodic work: open gates, take and write, flush, discover new topics."""
        now = time.monotonic()
        if self._pending and self._gates.due(now):
            self.open_gates()
        if self._takes.due(now):
            self.take_all()
        if self._flushes.due(now):
            self.poll()
        if self._discoveries.due(now):
            self.discover()

    # -- topics ------------------------------------------------------------------------------
    def unmatched_topics(self) -> list[str]:
        """state_last: the graph topics recorded here not yet subscribed or without a publisher (/clock: lockstep)."""
        waiting = [
            topic
            for topic in KNOWN_TYPES
            if topic != STATE.name
            and (topic != CLOCK_TOPIC or self.lockstep)
            and (
                topic in self._pending
                or (self._subs.get(topic) is not None and self._subs[topic].get_publisher_count() < 1)
            )
        ]
        return waiting

    def open_gates(self) -> None:
        """Subscribe the pending graph topics whose time has come; /halfcar/state last.

        * reader_order: /halfcar/command and /halfcar/road once the plant's readers of them are
          discovered (:class:`~halfcar_ros.nodes.reader_order.ReaderOrderGate`), the states once the
          controller's and the power monitor's are.  A writer hands each sample to its readers
          in the order it matched them: a recorder matched first delays the graph's own hops.
        * state_last: /halfcar/state once every other topic has matched (or match_timeout
          passed).  The plant waits for its state subscribers before its first step, so the
          recorder's state subscription coming last means every other writer (road_profile,
          controller, power_monitor, the plant's /clock) has matched this recorder before
          anything is published.  Without it a short run could end before discovery had matched,
          say, power_monitor's writer to the recorder: the bag had no /halfcar/power at all.
        """
        if self.bag is None or not self._pending:
            return
        for topic, gate in list(self._pending.items()):
            if topic != STATE.name and gate is not None and gate.ready():
                del self._pending[topic]
                self._subscribe(topic, KNOWN_TYPES[topic], qos_for(self.mode))
                if gate.timed_out:
                    self.log("warning", gate.waited_text())
        if STATE.name not in self._pending:
            return
        waited = time.monotonic() - self._gate_started
        state_gate = self._pending[STATE.name]
        waiting = self.unmatched_topics() if self.state_last else []
        readers_first = state_gate is None or state_gate.ready()
        if (waiting or not readers_first) and waited < self.match_timeout:
            return
        if len(self._pending) > 1:
            return  # the other gates open (or time out) first
        del self._pending[STATE.name]
        if state_gate is not None and not readers_first:
            missing = " / ".join(state_gate.missing())
            self.log("warning", f"{STATE.name}: no {missing} after {waited:.1f} s; subscribing anyway")
        if waiting:
            self.log(
                "warning",
                f"no publisher of {', '.join(waiting)} after match_timeout = {self.match_timeout:g} s; "
                f"subscribing {STATE.name} anyway (the bag will lack what they publish before they match)",
            )
        self.note_command_publishers()  # the controller is there now: the plant starts once this subscribes
        self._subscribe(STATE.name, KNOWN_TYPES[STATE.name], qos_for(self.mode))
        self.extra["state_subscribed_after_s"] = round(waited, 3)

    def wants(self, topic: str) -> bool:
        if self.explicit_topics is not None:
            return topic in self.explicit_topics
        return topic.startswith(DEFAULT_PREFIX) or topic == CLOCK_TOPIC

    def discover(self) -> None:
        """Subscribe to every wanted topic that has appeared in the graph since the last poll."""
        if self.bag is None:
            return
        self.note_command_publishers()
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subs or topic in self._pending or not self.wants(topic) or not types:
                continue  # (open_gates subscribes the pending ones)
            self._subscribe(topic, types[0], self._adapted_qos(topic))

    def _adapted_qos(self, topic: str) -> Any:
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        offered = [info.qos_profile for info in self.get_publishers_info_by_topic(topic)]
        reliable = bool(offered) and all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
        transient = bool(offered) and all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=1000,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE,
        )

    def _subscribe(self, topic: str, msgtype: str, qos: Any) -> None:
        try:
            cls = message_class(msgtype)
        except (ImportError, AttributeError, ValueError):
            self.log("warning", f"not recording {topic}: message type {msgtype} is not installed")
            self._subs[topic] = None
            return
        self._types[topic] = msgtype
        self.counts[topic] = 0
        self._last_stamp[topic] = 0
        self._subs[topic] = self.untaken_reader(cls, topic, qos)

    def take_all(self) -> int:
        """Take every message received so far on every topic and write them in order of reception.

        The log time of a message is the middleware's ``received_timestamp`` (never before the
        previous one of its topic, so a topic's order is kept), its publish time the publisher's
        ``source_timestamp``, as rosbag2 records them; the number written is returned.
        """
        if self.bag is None:
            return 0
        batch: list[tuple[int, str, bytes, int]] = []
        last = self._last_stamp
        for topic, sub in self._subs.items():
            if sub is None:
                continue
            previous = last[topic]
            for blob, info in take_messages(sub):
                stamp = int(info.get("received_timestamp") or 0) or time.time_ns()
                previous = stamp if stamp > previous else previous
                batch.append((previous, topic, blob, int(info.get("source_timestamp") or 0) or previous))
            last[topic] = previous
        if not batch:
            return 0
        if self.usage.cpu_first_message is None:
            self.usage.cpu_first_message = time.process_time()
        batch.sort(key=_stamp_of)  # stable: a topic's messages keep their order
        bag = self.bag
        counts = self.counts
        continuity = self.continuity
        for stamp, topic, blob, published in batch:
            if topic not in self._added:
                self._add_topic(topic)
            bag.write(topic, stamp, blob, published)
            counts[topic] += 1
            continuity.see(topic, blob)
        self.counters.msgs_in += len(batch)
        return len(batch)

    def _add_topic(self, topic: str) -> None:
        assert self.bag is not None
        offered = [qos_from_rclpy(info.qos_profile) for info in self.get_publishers_info_by_topic(topic)]
        self.bag.add_topic(topic, self._types[topic], qos=offered or None)
        self._added.add(topic)

    def note_command_publishers(self) -> None:
        """Into the bag's custom_data: every node seen publishing /halfcar/command (the run's controller)."""
        if self.bag is not None and self.command_publishers.poll():
            self.bag.update_custom_data({KEY_COMMAND_PUBLISHERS: publishers_text(self.command_publishers.seen)})

    # -- durability and end --------------------------------------------------------------------
    def poll(self) -> None:
        if self.bag is not None:
            self.bag.poll()

    def drain(self) -> int:
        """Record every message already received by the middleware but not yet taken (at close).

        At the end of a run the publishers have waited for their messages to be acknowledged, which
        means they are in this node's reader queues -- not that they were taken.
        """
        total = 0
        while self.bag is not None:
            taken = self.take_all()
            total += taken
            if taken == 0:
                break
        if total:
            self.extra["drained_at_close"] = total
        return total

    def close_bag(self) -> None:
        """Write the last chunk, the MCAP summary and the final metadata.yaml (idempotent)."""
        bag, self.bag = self.bag, None
        if bag is not None:
            bag.close()
            recorded = sum(self.counts.values())
            self.log("info", f"bag closed: {self.output} ({recorded} messages)")
            if recorded == 0:
                self.log(
                    "warning",
                    "the bag is empty: no publisher of the recorded topics was seen (ROS_DOMAIN_ID "
                    f"{os.environ.get('ROS_DOMAIN_ID', 'unset')}: the graph's? the same discovery range?)",
                )

    def finish(self) -> None:
        super().finish()
        self.note_command_publishers()
        self.drain()
        self.close_bag()

    def destroy_node(self) -> None:
        self.close_bag()
        super().destroy_node()

    def startup_text(self) -> str:
        topics = ", ".join(self.explicit_topics) if self.explicit_topics else f"{DEFAULT_PREFIX}* and {CLOCK_TOPIC}"
        return f"start: recording {topics} to {self.output} (flush every {self.flush_interval:g} s)"

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = super().summary()
        out["bag"] = str(self.output)
        out["messages_by_topic"] = dict(self.counts)
        out["messages_recorded"] = sum(self.counts.values())
        # steps missing from the every-step topics (states, road, power), with when
        out["step_gaps"] = self.continuity.report()
        return out

    def summary_keys(self) -> tuple[str, ...]:
        return ("messages_recorded", "bag")


def _stamp_of(entry: tuple[int, str, bytes, int]) -> int:
    return entry[0]


def main(argv: Sequence[str] | None = None) -> None:
    sys.exit(run_node(RecorderNode.NODE_NAME, RecorderNode, argv, __doc__ or ""))


if __name__ == "__main__":
    main()
