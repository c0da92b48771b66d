"""bag_player node: republishes a recorded bag's topics (serialized CDR bytes) with their recorded QoS.

``ros2 run halfcar_ros bag_player --ros-args -p bag:=DIR [-p rate:=1.0] [-p topics:=[/halfcar/state]]
[-p start_offset:=0.5] [-p clock:=true] [-p loop:=false] [-p wait_for_subscribers:=1]``

Every topic of the bag (or ``topics``), in log-time order, exactly as stored, each to a raw
publisher of its recorded type with its publishers' recorded QoS merged as rosbag2's player does
(:mod:`~halfcar_ros.nodes.playback_qos`; ``durability``/``reliability``/``qos_depth`` override it).
``rate`` r > 0 puts message i at ``w0 + (log_i - log_0) / r`` on an absolute schedule (lateness
never accumulates); ``rate 0`` plays as fast as possible, with each reliable topic's history
raised to its message count (:data:`MAX_SPEED_DEPTH`) so a burst can be repaired from the writer.
``clock:=true`` publishes ``/clock`` at each new ``t`` of the rows before the rows.  It checks the
whole bag before it publishes anything (one line and exit 2 on a damaged or bad input), waits for
``wait_for_subscribers`` per topic, and at the end for its readers' acknowledgements.  The
parameters: doc/recording-and-analysis.md.  :func:`run` is its ``main``, built from
:mod:`halfcar_ros.nodes.runner`'s steps: the player follows its own schedule instead of a node loop.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from rclpy.executors import Executor

from halfcar_ros.bag.index import index_bag, sim_time_of
from halfcar_ros.bag.metadata import CLOCK_QOS
from halfcar_ros.bag.stream import iter_raw_messages, verify_bag
from halfcar_ros.bag.writer import BagError
from halfcar_ros.core.params import ParamError
from halfcar_ros.nodes.base import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK, HalfcarNode
from halfcar_ros.nodes.local_params import PLAYER_PARAMS
from halfcar_ros.nodes.message_types import message_class
from halfcar_ros.nodes.play_options import TOPICS_DESCRIPTION, check_topics, read_play_options, select_topics
from halfcar_ros.nodes.playback_qos import merge_profiles, to_rclpy_qos
from halfcar_ros.nodes.publisher import Pub
from halfcar_ros.nodes.reports import write_summary
from halfcar_ros.nodes.ros_args import format_override, help_requested, parse_ros_args, prevalidate
from halfcar_ros.nodes.runner import build_node, error_line, init_rclpy, make_executor, spin_some
from halfcar_ros.nodes.teardown import shutdown_quietly
from halfcar_ros.topics import CLOCK_TOPIC, CLOCK_TYPE, FLOAT64_MULTI_ARRAY, encode_clock

NODE_NAME = "bag_player"
#: rate 0 (as fast as possible): a reliable topic's KEEP_LAST depth is raised to its message count,
#: at most this, so that samples a burst loses in a reader's transport buffers are repaired from
#: the writer's history.  (The history depth is not part of QoS matching: no compatibility changes.)
MAX_SPEED_DEPTH = 100000
#: rate 0: serve the executor (other nodes of the process, signals) every this many messages.
SPIN_EVERY = 64


# ---------------------------------------------------------------------------------------------
# The node
# ---------------------------------------------------------------------------------------------
class BagPlayerNode(HalfcarNode):
    """Plays a bag: :meth:`play` publishes its messages on schedule while serving an executor."""

    NODE_NAME = NODE_NAME
    USE_SIM_TIME_IN_LOCKSTEP = False  # the schedule is wall time; the player may itself publish /clock

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        from rcl_interfaces.msg import ParameterDescriptor

        self.declare_parameter(
            "topics", "", ParameterDescriptor(name="topics", description=TOPICS_DESCRIPTION, dynamic_typing=True)
        )
        source = self.params.source if kwargs.get("params_source") else f"node '{NODE_NAME}' parameters"
        self.options = read_play_options(self.local_params, self.get_parameter("topics").value, source)
        try:
            self.index = index_bag(self.options.bag)
            verify_bag(self.options.bag)  # complete, every chunk's CRC: never play damaged bytes, fail before the start
        except BagError as exc:
            raise ParamError(exc.source, "bag", exc.message) from None
        selected = select_topics(self.options, self.index, source)
        self.skipped: dict[str, str] = {}
        self.pubs: dict[str, Pub] = {}
        self.qos_text: dict[str, str] = {}
        self.notes: list[str] = []
        self.raised: list[str] = []  # topics whose depth was raised for rate 0
        for name in selected:
            self._add_topic(name, source)
        self.topics = list(self.pubs)
        self.clock_pub: Pub | None = None
        self.generate_clock = self.options.clock and CLOCK_TOPIC not in self.pubs
        if self.generate_clock:
            self._add_clock()
        self.counts: dict[str, int] = dict.fromkeys(self.topics, 0)
        self.clock_count = 0
        self.passes = 0
        self.span_done_ns = 0  # bag time played in the finished passes
        self.span_pass_ns = 0  # ... and in the current one
        self.play_started: float | None = None
        self.play_finished: float | None = None
        self.first_wall: float | None = None  # wall time of the first and the last message published
        self.last_wall: float | None = None
        self.max_lateness_s = 0.0

    def _add_topic(self, name: str, source: str) -> None:
        """A raw publisher of the bag's topic ``name`` with its recorded QoS merged (or overridden)."""
        opts = self.options
        topic = self.index.topics[name]
        try:
            cls = message_class(topic.msgtype)
        except (ImportError, AttributeError, ValueError):
            if opts.filter:
                raise ParamError(source, "topics", f"{name}: message type {topic.msgtype!r} is not installed") from None
            self.skipped[name] = f"type {topic.msgtype} not installed"
            return
        default = CLOCK_QOS if topic.msgtype == CLOCK_TYPE else None
        fast = min(topic.count, MAX_SPEED_DEPTH) if opts.rate == 0.0 else 0
        offered = to_rclpy_qos(
            merge_profiles(topic.qos), opts.reliability, opts.durability, opts.qos_depth, default, min_depth=fast
        )
        self.qos_text[name] = offered.text
        if offered.note:
            self.notes.append(f"{name}: {offered.note}")
        if offered.raised_depth:
            self.raised.append(name)
        self.pubs[name] = self._make_pub(cls, name, offered.profile)

    def _add_clock(self) -> None:
        """The publisher of the generated ``/clock``, with the bag's /clock QoS if it has one."""
        from rosgraph_msgs.msg import Clock

        opts = self.options
        bag_clock = self.index.topics.get(CLOCK_TOPIC)
        offered = to_rclpy_qos(
            merge_profiles(bag_clock.qos) if bag_clock else None,
            opts.reliability, opts.durability, opts.qos_depth, default=CLOCK_QOS,
        )  # fmt: skip
        self.qos_text[CLOCK_TOPIC + " (generated)"] = offered.text
        self.clock_pub = self._make_pub(Clock, CLOCK_TOPIC, offered.profile)

    def _make_pub(self, cls: Any, topic: str, qos: Any) -> Pub:
        pub = Pub(self.create_publisher(cls, topic, qos))
        self._pubs.append(pub)  # flushed (acknowledgements awaited) at the end
        return pub

    # -- playing -------------------------------------------------------------------------------
    def messages(self) -> Iterator[tuple[str, int, bytes]]:
        """(topic, log time, CDR bytes) of the played messages, from start + offset, in log-time order."""
        first_ns = self.index.start_ns + round(self.options.start_offset * 1e9)
        for topic, t_ns, blob in iter_raw_messages(self.options.bag, self.topics):
            if t_ns >= first_ns:
                yield topic, t_ns, blob

    def wait_for_matches(self, executor: Any, should_stop: Callable[[], bool]) -> bool:
        """Wait until every played topic has ``wait_for_subscribers`` matched subscriptions."""
        need = self.options.wait_for_subscribers
        if need <= 0 or not self.topics:
            return True
        timeout = self.options.wait_timeout
        started = time.monotonic()
        deadline = started + timeout
        while not should_stop():
            missing = {t: p.publisher.get_subscription_count() for t, p in self.pubs.items()}
            missing = {t: n for t, n in missing.items() if n < need}
            if not missing:
                self.extra["subscriber_wait_s"] = round(time.monotonic() - started, 3)
                return True
            if time.monotonic() >= deadline:
                lacking = ", ".join(f"{t} has {n}" for t, n in missing.items())
                self.fail(f"timed out after {timeout:g} s waiting for {need} subscriber(s) per topic: {lacking}")
                return False
            spin_some(executor, 0.01)
        return False

    def play(self, executor: Any, should_stop: Callable[[], bool]) -> None:
        """The whole run: wait for subscribers, publish every message on schedule (loop), finish.

        ``executor`` is served while waiting (other nodes of the process keep running); with
        ``rate 0`` it is given a turn every :data:`SPIN_EVERY` messages.
        """
        if not self.wait_for_matches(executor, should_stop):
            return
        self.play_started = time.monotonic()
        clock_pub = self.clock_pub
        pubs = {t: p.publisher for t, p in self.pubs.items()}
        counts = self.counts
        rate = self.options.rate
        last_clock = float("-inf")
        while not should_stop():
            wall0: float | None = None
            log0 = 0
            n = 0
            for topic, t_ns, blob in self.messages():
                if wall0 is None:
                    wall0, log0 = time.monotonic(), t_ns
                    if self.first_wall is None:
                        self.first_wall = wall0
                if rate > 0.0:
                    due = wall0 + (t_ns - log0) * 1e-9 / rate
                    while True:
                        remaining = due - time.monotonic()
                        if remaining <= 0.0:
                            break
                        spin_some(executor, min(remaining, 0.05))
                        if should_stop():
                            self._end()
                            return
                    self.max_lateness_s = max(self.max_lateness_s, -remaining)
                else:
                    n += 1
                    if n % SPIN_EVERY == 0:
                        spin_some(executor, 0.0)
                        if should_stop():
                            self._end()
                            return
                if clock_pub is not None:
                    t = sim_time_of(topic, blob) if self.index.topics[topic].msgtype == FLOAT64_MULTI_ARRAY else None
                    if t is not None and t > last_clock:
                        clock_pub.publish(encode_clock(t))
                        self.clock_count += 1
                        last_clock = t
                pubs[topic].publish(blob)
                counts[topic] += 1
                self.span_pass_ns = t_ns - log0
                self.last_wall = time.monotonic()
            self.passes += 1
            self.span_done_ns += self.span_pass_ns
            self.span_pass_ns = 0
            if not self.options.loop or wall0 is None:
                break
            last_clock = float("-inf")
        self._end()

    def _end(self) -> None:
        self.play_finished = time.monotonic()
        self.counters.msgs_out = sum(self.counts.values()) + self.clock_count
        self.finish()

    # -- reporting -----------------------------------------------------------------------------
    def startup_text(self) -> str:
        opts = self.options
        speed = "as fast as possible" if opts.rate == 0.0 else f"rate {opts.rate:g}"
        qos = ", ".join(f"{t} [{q}]" for t, q in self.qos_text.items())
        text = (
            f"start: playing {self.index.path} ({self.index.duration_s:g} s) from offset {opts.start_offset:g} s, "
            f"{speed}{', loop' if opts.loop else ''}; topics: {qos or 'none'}"
        )
        if opts.wait_for_subscribers:
            text += f"; waiting for {opts.wait_for_subscribers} subscriber(s) per topic"
        if self.notes:
            text += "; QoS substituted: " + "; ".join(self.notes)
        if self.raised:
            text += (
                f"; as fast as possible: the history of {len(self.raised)} reliable topic(s) raised to their "
                f"message count (<= {MAX_SPEED_DEPTH}) so that a reader can repair a burst"
            )
        if self.skipped:
            text += "; not played: " + ", ".join(f"{t} ({why})" for t, why in self.skipped.items())
        return text

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = super().summary()
        wall = 0.0
        if self.play_started is not None:
            wall = (self.play_finished or time.monotonic()) - self.play_started
        span = (self.span_done_ns + self.span_pass_ns) * 1e-9
        total = sum(self.counts.values())
        publishing = 0.0  # wall time from the first to the last message
        if self.first_wall is not None and self.last_wall is not None:
            publishing = self.last_wall - self.first_wall
        out.update(
            {
                "bag": str(self.index.path),
                "messages_by_topic": dict(self.counts),
                "messages_played": total,
                "clock_published": self.clock_count,
                "passes": self.passes,
                "play_wall_s": round(wall, 6),
                "bag_time_played_s": round(span, 9),
                "speed_factor": (span / publishing) if publishing > 0 else None,
                "msgs_per_s": (total / wall) if wall > 0 else None,
                "max_lateness_ms": round(self.max_lateness_s * 1e3, 3),
            }
        )
        return out

    def summary_text(self) -> str:
        s = self.summary()
        per_topic = ", ".join(f"{t} {n}" for t, n in s["messages_by_topic"].items())
        text = (
            f"summary: played {s['messages_played']} messages ({per_topic})"
            + (f", /clock {s['clock_published']} generated" if self.generate_clock else "")
            + f" in {s['play_wall_s']:.3f} s wall, {s['bag_time_played_s']:.3f} s of bag time"
        )
        if s["speed_factor"] is not None:
            text += f", achieved rate {s['speed_factor']:.3g}x"
        if s["msgs_per_s"] is not None:
            text += f", {s['msgs_per_s']:.0f} msgs/s"
        if self.options.rate > 0:
            text += f", max lateness {s['max_lateness_ms']:.3g} ms"
        if self.options.loop:
            text += f", {s['passes']} passes"
        if "subscriber_wait_s" in s:
            text += f", waited {s['subscriber_wait_s']:.3g} s for subscribers"
        if "ack_wait_s" in s:
            text += f", {s['ack_wait_s']:.3g} s for acknowledgements"
        if s["ack_stalls"]:
            text += f", {s['ack_stalls']} publisher(s) not acknowledged within {self.options.ack_timeout:g} s"
        if s.get("stopped_by_signal"):
            text += ", stopped by signal"
        if s["error"]:
            text += f"; error: {s['error']}"
        return text


# ---------------------------------------------------------------------------------------------
# main
# ---------------------------------------------------------------------------------------------
def player_usage() -> str:
    """``--help``: the command line and every player parameter with what it allows."""
    first = (__doc__ or "").strip().splitlines()[0]
    lines = [
        f"usage: ros2 run halfcar_ros {NODE_NAME} --ros-args -p bag:=DIR [-p name:=value ...]",
        f"  {first}",
        "  Parameters:",
        f"    {'topics':<21} {TOPICS_DESCRIPTION}",
    ]
    for spec in PLAYER_PARAMS:
        default = format_override(spec.default) if spec.default != "" else "''"
        lines.append(f"    {spec.name:<21} {spec.description}; allowed: {spec.allowed()}; default {default}")
    return "\n".join(lines)


def run(argv: Sequence[str] | None = None) -> int:
    """``main()`` of the player (the steps of :func:`halfcar_ros.nodes.runner.run_node`): returns the exit code."""
    args = list(sys.argv if argv is None else argv)
    if help_requested(args):
        print(player_usage())
        return EXIT_OK
    try:
        ros_args = parse_ros_args(args)
        prevalidate(NODE_NAME, ros_args, special={"topics": check_topics})
    except ParamError as exc:
        error_line(NODE_NAME, exc)
        return EXIT_BAD_INPUT
    context, stop = init_rclpy(args)
    node: BagPlayerNode | None = None
    executor: Executor | None = None
    code = EXIT_OK
    try:
        built = build_node(NODE_NAME, BagPlayerNode, ros_args, context)
        if not isinstance(built, BagPlayerNode):
            return EXIT_BAD_INPUT
        node = built
        executor = make_executor(context)
        executor.add_node(node)
        node.log("info", node.startup_text())
        node.play(executor, lambda: stop.set)
        if stop.set:
            node.extra["stopped_by_signal"] = True
        node.final_flush(node.options.ack_timeout)
        code = node.exit_code
        text = node.summary_text()
        node.log("info", text)
        write_summary({**node.summary(), "summary_line": text.removeprefix("summary: ")})
    except KeyboardInterrupt:  # a second Ctrl-C during shutdown
        code = EXIT_OK
    except BagError as exc:  # the bag changed or broke while playing
        error_line(NODE_NAME, exc)
        code = EXIT_FAILED
    finally:
        final_code = EXIT_FAILED if sys.exc_info()[0] is not None else code  # an exception on its way out: 1
        shutdown_quietly(executor, node, context, lambda: final_code, NODE_NAME)
    return code


def main(argv: Sequence[str] | None = None) -> None:
    sys.exit(run(argv))


if __name__ == "__main__":
    main()
