"""bag_player node: republishes a recorded bag's topics (serialized CDR bytes) with their recorded QoS.

``ros2 run halfcar_ros bag_player --ros-args -p bag:=DIR [-p rate:=1.0] [-p topics:=[/halfcar/state]]
[-p start_offset:=0.5] [-p clock:=true] [-p loop:=false] [-p wait_for_subscribers:=1]``

* **What is played.** Every topic of the bag (``topics`` empty), or the listed ones (a string array
  ``[/a,/b]`` or a comma-separated string); a topic the bag does not have is an error naming the
  bag's topics.  Messages are published in log-time order (equal times in file order, as written)
  exactly as stored: the CDR bytes go to a raw publisher of the recorded type (``Float64MultiArray``,
  ``Clock``, ``String``, ... -- any installed message type).
* **Timing** (``rate``).  ``rate`` r > 0: message i is due at wall time ``w0 + (log_i - log_0) / r``
  -- an absolute schedule on ``time.monotonic``, so lateness never accumulates (a late message is
  sent at once and the next keeps its own due time); ``rate 1.0`` is recorded speed.  ``rate 0``:
  as fast as possible.  ``log_0`` is the bag's start plus ``start_offset``; messages logged
  earlier are skipped.  Bags of ``simulate`` are stamped with the simulation time, live
  recordings with the receive (wall) time, so rate 1.0 reproduces either run's pace.
* **/clock** (``clock:=true``): a ``rosgraph_msgs/Clock`` at the simulation time ``t`` (element 0)
  of the played ``Float64MultiArray`` messages, published before the first message of each new
  ``t`` (so a ``use_sim_time`` node sees the time of a row before the row).  If the bag's own
  ``/clock`` is among the played topics it is played as recorded instead (it already is the sim
  time) and nothing is generated.
* **QoS.** Each topic's publisher offers the profile recorded in the bag (its publishers' offered
  profiles).  Several recorded profiles are merged as rosbag2's player does: best effort unless
  all were reliable, volatile unless all were transient local.  Where the recording has no usable
  history (``unknown`` / ``system_default`` or depth 0, as Fast DDS reports remote publishers) the
  publisher keeps the last :data:`FALLBACK_DEPTH` messages, and the start-up line says so.
  ``durability`` / ``reliability`` / ``qos_depth`` override the recorded policies for every topic
  (e.g. ``durability:=transient_local`` to feed the graph's nodes, whose subscriptions are
  transient local (``common.qos_for``), from an offline ``simulate`` bag, whose topics are
  recorded volatile; a transient-local offer also serves volatile readers).  With ``rate 0`` a
  reliable topic's KEEP_LAST depth is raised to its message count (:data:`MAX_SPEED_DEPTH`) so
  that samples lost in the burst can be repaired from the writer.  A reader whose own history is
  shorter than the burst and whose callbacks fall behind still loses messages (DDS keep-last
  semantics; measured: a depth-100 reader in another process got 29252 of 30004 at rate 0, all
  at rate 1): feed such readers at a finite ``rate``.
* **Start and end.** Before the first message the player waits up to ``wait_timeout`` seconds until
  every played topic (not a generated /clock) has at least ``wait_for_subscribers`` matched
  subscriptions (0: do not wait); if they do not appear the run fails (exit code 1).  After the
  last message it waits up to ``ack_timeout`` seconds until every reliable reader has
  acknowledged everything, logs a summary line (messages per topic, wall duration, bag time
  played, achieved speed factor and message rate) and exits 0.  ``loop:=true`` plays the bag
  again and again until SIGINT.  SIGINT / SIGTERM stop it cleanly (exit 0, summary printed).
* **Bad input** (a missing or incomplete bag, a negative ``rate``, an unknown topic, an offset
  past the end, ...): one line naming the bag or the parameter, and exit code 2.

Work-around of :mod:`halfcar_ros.nodes.common` (not edited): ``run_node`` spins an executor until
the node is done, while the player needs its own schedule, and ``prevalidate`` knows only scalar
parameters, while ``topics`` may be a string array; :func:`main` is therefore this module's own
(same exit codes, one-line errors, signals, start-up and summary lines as ``run_node``).
"""

from __future__ import annotations

import struct
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from halfcar_ros.bag.metadata import CLOCK_QOS, QosProfile, parse_qos, topics_from_metadata
from halfcar_ros.bag.reader import bag_files, iter_raw_messages, load_bag, verify_bag
from halfcar_ros.bag.writer import BagError
from halfcar_ros.core.params import (
    ROS_BUILTIN_PARAMETERS,
    SPECS,
    ParamError,
    ParamSpec,
    params_from_mapping,
    read_params_file,
)
from halfcar_ros.nodes.common import (
    EXIT_BAD_INPUT,
    EXIT_FAILED,
    EXIT_OK,
    NODE_LOCAL,
    Pub,
    build_node,
    check_local,
    format_override,
    help_requested,
    init_rclpy,
    make_executor,
    make_node_class,
    one_line,
    parse_ros_args,
    shutdown_quietly,
    write_summary,
)
from halfcar_ros.topics import (
    CLOCK_TOPIC,
    CLOCK_TYPE,
    FLOAT64_MULTI_ARRAY,
    LAYOUTS,
    decode_float64_multi_array,
    encode_clock,
)

NODE_NAME = "bag_player"
#: KEEP_LAST depth of a topic whose recorded history is unusable (unknown, system default, depth 0).
FALLBACK_DEPTH = 1000
#: rate 0 (as fast as possible): a reliable topic's KEEP_LAST depth is raised to its message count,
#: at most this.  A burst fills the reader's transport buffers and lost samples must be repaired
#: from the writer's history; measured across processes: a 1001-message burst with the recorded
#: depth 10 lost messages, with the whole topic in the history none.  (The history depth is not
#: part of QoS matching, so this changes no compatibility; acknowledgement-based pacing instead
#: costs a heartbeat period per wait.)
MAX_SPEED_DEPTH = 100000
#: rate 0: serve the executor (other nodes of the process, signals) every this many messages.
SPIN_EVERY = 64
_INFINITE_NS = 9223372036854775807

#: The player's own parameters (not physics): its node-local parameters; ``topics`` is :data:`TOPICS_SPEC`.
PLAYER_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("bag", "", "", "bag to play: a rosbag2 directory (metadata.yaml + .mcap) or one .mcap file (required)"),
    ParamSpec("rate", 1.0, "", "playback speed factor: 1.0 recorded speed, r: r times faster; 0: as fast as "
              "possible", low=0.0, high=1.0e6),
    ParamSpec("start_offset", 0.0, "s", "skip the messages logged before the bag's start plus this", low=0.0,
              high=1.0e9),
    ParamSpec("clock", False, "", "publish /clock at the sim time t (element 0) of the played Float64MultiArray "
              "messages (unless the bag's own /clock is played)"),
    ParamSpec("loop", False, "", "play the bag again and again until SIGINT"),
    ParamSpec("wait_for_subscribers", 0, "", "before playing, wait until every played topic has this many "
              "matched subscriptions (0: do not wait)", low=0, high=1000),
    ParamSpec("wait_timeout", 30.0, "s", "how long to wait for wait_for_subscribers (then the run fails)",
              low=0.0, high=3600.0, low_open=True),
    ParamSpec("ack_timeout", 5.0, "s", "at the end, how long to wait for reliable readers to acknowledge",
              low=0.0, high=600.0),
    ParamSpec("durability", "recorded", "", "durability offered on every topic", choices=("recorded", "volatile",
              "transient_local")),
    ParamSpec("reliability", "recorded", "", "reliability offered on every topic", choices=("recorded", "reliable",
              "best_effort")),
    ParamSpec("qos_depth", 0, "", "KEEP_LAST depth of every publisher (0: as recorded, "
              f"{FALLBACK_DEPTH} where the recording has no usable depth)", low=0, high=1000000),
)  # fmt: skip
NODE_LOCAL.setdefault(NODE_NAME, PLAYER_PARAMS)
TOPICS_DESCRIPTION = "topics to play: a string array [/a,/b] or a comma-separated string; empty: every topic of the bag"

HalfcarNode = make_node_class()


# ---------------------------------------------------------------------------------------------
# Parameters
# ---------------------------------------------------------------------------------------------
def check_topics(value: object, source: str) -> list[str]:
    """The ``topics`` filter as a list (``[]``: every topic); :class:`ParamError` if it is not topic names."""
    if value is None:  # rclpy's value of an empty array (-p topics:=[])
        items = []
    elif isinstance(value, str):
        items = [t.strip() for t in value.split(",") if t.strip()]
    elif isinstance(value, (list, tuple)) and all(isinstance(t, str) for t in value):
        items = [t.strip() for t in value if t.strip()]
    else:
        raise ParamError(source, "topics", f"got {value!r}; allowed: {TOPICS_DESCRIPTION}")
    bad = [t for t in items if not t.startswith("/")]
    if bad:
        raise ParamError(source, "topics", f"got {bad[0]!r}; allowed: absolute topic names (starting with '/')")
    return list(dict.fromkeys(items))


def prevalidate_player(args: Sequence[str]) -> None:
    """Check ``--params-file`` and ``-p`` values before ``rclpy.init`` (:class:`ParamError`, one line).

    As :func:`halfcar_ros.nodes.common.prevalidate`, plus the ``topics`` array.
    """
    ros_args = parse_ros_args(args)
    cli = "<command line -p>"
    merged: dict[str, tuple[object, str]] = {}
    for path in ros_args.params_files:
        for name, value in read_params_file(path, node=NODE_NAME).items():
            merged[name] = (value, path)
    for name, value in ros_args.overrides.items():
        merged[name] = (value, cli)
    local = {spec.name: spec for spec in PLAYER_PARAMS}
    flat: dict[str, object] = {}
    for name, (value, src) in merged.items():
        if name in ROS_BUILTIN_PARAMETERS:
            continue
        if name == "topics":
            check_topics(value, src)
        elif name in local:
            check_local(local[name], value, src)
        elif name in SPECS:
            flat[name] = SPECS[name].check(value, src)
        else:
            params_from_mapping({name: value}, src)  # raises: unknown parameter, with the closest name
    params_from_mapping(flat, ros_args.params_files[-1] if ros_args.params_files else cli)


# ---------------------------------------------------------------------------------------------
# QoS
# ---------------------------------------------------------------------------------------------
def merge_profiles(profiles: Sequence[QosProfile]) -> QosProfile | None:
    """One offer from several recorded ones (rosbag2's rule): reliable / transient local only if all were."""
    if not profiles:
        return None
    first = profiles[0]
    reliability = first.reliability
    durability = first.durability
    if any(p.reliability != reliability for p in profiles):
        reliability = "best_effort"
    if any(p.durability != durability for p in profiles):
        durability = "volatile"
    depth = max(p.depth for p in profiles)
    history = first.history if all(p.history == first.history for p in profiles) else "keep_last"
    return QosProfile(
        history=history,
        depth=depth,
        reliability=reliability,
        durability=durability,
        deadline=first.deadline,
        lifespan=first.lifespan,
        liveliness=first.liveliness,
        liveliness_lease_duration=first.liveliness_lease_duration,
        avoid_ros_namespace_conventions=first.avoid_ros_namespace_conventions,
    )


@dataclass(frozen=True)
class OfferedQos:
    """The rclpy ``QoSProfile`` a topic is played with, and how it was derived (for the start-up line)."""

    profile: Any
    text: str  # e.g. "reliable volatile keep_last 10"
    note: str  # "" or what was substituted ("no recorded history: keep_last 1000")
    raised_depth: bool = False  # the depth was raised to ``min_depth``


def _duration(d: Any) -> Any:
    """A recorded {sec, nsec} as an rclpy Duration; None for infinite or zero (rmw default: infinite)."""
    from rclpy.duration import Duration

    ns = int(d.sec) * 1_000_000_000 + int(d.nsec)
    if ns <= 0 or ns >= _INFINITE_NS or d.sec >= 9223372036:
        return None
    return Duration(nanoseconds=ns)


def to_rclpy_qos(
    recorded: QosProfile | None,
    reliability: str = "recorded",
    durability: str = "recorded",
    depth: int = 0,
    default: QosProfile | None = None,
    min_depth: int = 0,
) -> OfferedQos:
    """Map a stored profile (version-9 policy names) to an rclpy ``QoSProfile``, with the overrides.

    ``recorded`` None (the bag has no profile for the topic): ``default`` (rclpy's default
    publisher profile, or /clock's).  History ``unknown`` / ``system_default`` or depth 0 become
    KEEP_LAST :data:`FALLBACK_DEPTH`; ``best_available`` (a subscription-only request) becomes the
    stronger policy (reliable, transient local); ``unknown`` / ``system_default`` reliability and
    durability become reliable and volatile (rclpy's defaults).  ``min_depth`` raises a smaller
    KEEP_LAST depth (not an override of ``depth``) for a reliable offer: see :data:`MAX_SPEED_DEPTH`.
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy

    notes: list[str] = []
    raised = False
    p = recorded if recorded is not None else (default or QosProfile())
    if recorded is None:
        notes.append("no recorded QoS: rclpy default")
    rel = p.reliability if reliability == "recorded" else reliability
    dur = p.durability if durability == "recorded" else durability
    rel_policy = {
        "reliable": ReliabilityPolicy.RELIABLE,
        "best_effort": ReliabilityPolicy.BEST_EFFORT,
        "best_available": ReliabilityPolicy.RELIABLE,
    }.get(rel, ReliabilityPolicy.RELIABLE)
    dur_policy = {
        "volatile": DurabilityPolicy.VOLATILE,
        "transient_local": DurabilityPolicy.TRANSIENT_LOCAL,
        "best_available": DurabilityPolicy.TRANSIENT_LOCAL,
    }.get(dur, DurabilityPolicy.VOLATILE)
    if rel not in ("reliable", "best_effort"):
        notes.append(f"recorded reliability {rel}: {rel_policy.name.lower()}")
    if dur not in ("volatile", "transient_local"):
        notes.append(f"recorded durability {dur}: {dur_policy.name.lower()}")
    if depth > 0:
        history, keep = HistoryPolicy.KEEP_LAST, depth
    elif p.history == "keep_all":
        history, keep = HistoryPolicy.KEEP_ALL, max(p.depth, 1)
    elif p.history == "keep_last" and p.depth > 0:
        history, keep = HistoryPolicy.KEEP_LAST, p.depth
    else:
        history, keep = HistoryPolicy.KEEP_LAST, FALLBACK_DEPTH
        notes.append(f"recorded history {p.history} depth {p.depth}: keep_last {FALLBACK_DEPTH}")
    if (
        depth == 0
        and history == HistoryPolicy.KEEP_LAST
        and keep < min_depth
        and rel_policy == ReliabilityPolicy.RELIABLE
    ):
        keep = min_depth
        raised = True
    kwargs: dict[str, Any] = {
        "history": history,
        "depth": keep,
        "reliability": rel_policy,
        "durability": dur_policy,
        "avoid_ros_namespace_conventions": p.avoid_ros_namespace_conventions,
    }
    for name in ("deadline", "lifespan", "liveliness_lease_duration"):
        value = _duration(getattr(p, name))
        if value is not None:
            kwargs[name] = value
    if p.liveliness == "manual_by_topic":
        kwargs["liveliness"] = LivelinessPolicy.MANUAL_BY_TOPIC
    elif p.liveliness == "automatic":
        kwargs["liveliness"] = LivelinessPolicy.AUTOMATIC
    profile = QoSProfile(**kwargs)
    hist_text = "keep_all" if history == HistoryPolicy.KEEP_ALL else f"keep_last {keep}"
    text = f"{rel_policy.name.lower()} {dur_policy.name.lower()} {hist_text}"
    return OfferedQos(profile, text, "; ".join(notes), raised)


# ---------------------------------------------------------------------------------------------
# The bag
# ---------------------------------------------------------------------------------------------
@dataclass
class BagTopic:
    name: str
    msgtype: str
    qos: list[QosProfile]
    count: int


@dataclass
class BagIndex:
    """What the player needs to know of a bag before playing it: topics, types, QoS, time span [ns]."""

    path: Path
    topics: dict[str, BagTopic]
    start_ns: int
    end_ns: int

    @property
    def duration_s(self) -> float:
        return max(0, self.end_ns - self.start_ns) * 1e-9


def index_bag(path: str) -> BagIndex:
    """Topics, types, QoS and time span from ``metadata.yaml`` (or from the MCAP file of a bare ``.mcap``)."""
    bag_dir, info, _files = bag_files(path)
    if info:
        topics = {
            t.name: BagTopic(t.name, t.msgtype, list(t.offered_qos_profiles), t.message_count)
            for t in topics_from_metadata(info)
        }
        start = int((info.get("starting_time") or {}).get("nanoseconds_since_epoch", 0))
        duration = int((info.get("duration") or {}).get("nanoseconds", 0))
        return BagIndex(bag_dir, topics, start, start + duration)
    bag = load_bag(path)  # a bare .mcap file: the channels tell types and QoS
    topics = {}
    for name, msgtype in bag.msgtypes.items():
        try:
            qos = parse_qos(bag.qos_text.get(name, ""))
        except ValueError:
            qos = []
        stamps = bag.timestamps.get(name)
        topics[name] = BagTopic(name, msgtype, qos, 0 if stamps is None else len(stamps))
    stamps_all = [int(s[0]) for s in bag.timestamps.values() if len(s)] + [
        int(s[-1]) for s in bag.timestamps.values() if len(s)
    ]
    start = min(stamps_all) if stamps_all else 0
    end = max(stamps_all) if stamps_all else 0
    return BagIndex(Path(path), topics, start, end)


def message_class(msgtype: str) -> Any:
    """The rclpy message class of ``pkg/msg/Type`` (ImportError / AttributeError if not installed)."""
    import importlib

    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def sim_time_of(topic: str, blob: bytes) -> float | None:
    """Element 0 (``t``) of a serialized Float64MultiArray message, None if it has no data."""
    layout = LAYOUTS.get(topic)
    if layout is not None and len(blob) == len(layout.cdr_prefix) + 8 * layout.size:
        return float(struct.unpack_from("<d", blob, len(layout.cdr_prefix))[0])
    try:
        _label, data = decode_float64_multi_array(bytes(blob))
    except (ValueError, IndexError, struct.error, UnicodeDecodeError):
        return None
    return float(data[0]) if data.size else None


# ---------------------------------------------------------------------------------------------
# The node
# ---------------------------------------------------------------------------------------------
class BagPlayerNode(HalfcarNode):  # type: ignore[misc, valid-type]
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
        local = self.local_params
        self.filter = check_topics(self.get_parameter("topics").value, source)
        self.bag_arg = str(local.get("bag") or "")
        if not self.bag_arg:
            raise ParamError(source, "bag", "is required: -p bag:=DIR (a rosbag2 directory or an .mcap file)")
        self.rate = float(local.get("rate", 1.0))  # type: ignore[arg-type]
        self.start_offset = float(local.get("start_offset", 0.0))  # type: ignore[arg-type]
        self.clock = bool(local.get("clock", False))
        self.loop = bool(local.get("loop", False))
        self.wait_for_subscribers = int(local.get("wait_for_subscribers", 0))  # type: ignore[call-overload]
        self.wait_timeout = float(local.get("wait_timeout", 30.0))  # type: ignore[arg-type]
        self.ack_timeout = float(local.get("ack_timeout", 5.0))  # type: ignore[arg-type]
        try:
            self.index = index_bag(self.bag_arg)
            verify_bag(self.bag_arg)  # complete, every chunk's CRC: never play damaged bytes, fail before the start
        except BagError as exc:
            raise ParamError(exc.source, "bag", exc.message) from None
        known = self.index.topics
        unknown = [t for t in self.filter if t not in known]
        if unknown:
            raise ParamError(
                source,
                "topics",
                f"got {unknown[0]!r}, not a topic of {self.index.path}; its topics: {', '.join(known) or 'none'}",
            )
        if self.start_offset > 0 and self.start_offset > self.index.duration_s:
            raise ParamError(
                source,
                "start_offset",
                f"got {self.start_offset:g} s; the bag {self.index.path} lasts {self.index.duration_s:g} s",
            )
        selected = self.filter or list(known)
        self.skipped: dict[str, str] = {}
        self.pubs: dict[str, Pub] = {}
        self.qos_text: dict[str, str] = {}
        self.notes: list[str] = []
        self.raised: list[str] = []  # topics whose depth was raised for rate 0
        rel = str(local.get("reliability") or "recorded")
        dur = str(local.get("durability") or "recorded")
        depth = int(local.get("qos_depth", 0))  # type: ignore[call-overload]
        for name in selected:
            topic = known[name]
            try:
                cls = message_class(topic.msgtype)
            except (ImportError, AttributeError, ValueError):
                if self.filter:
                    raise ParamError(
                        source, "topics", f"{name}: message type {topic.msgtype!r} is not installed"
                    ) from None
                self.skipped[name] = f"type {topic.msgtype} not installed"
                continue
            default = CLOCK_QOS if topic.msgtype == CLOCK_TYPE else None
            fast = min(topic.count, MAX_SPEED_DEPTH) if self.rate == 0.0 else 0
            offered = to_rclpy_qos(merge_profiles(topic.qos), rel, dur, depth, default, min_depth=fast)
            self.qos_text[name] = offered.text
            if offered.note:
                self.notes.append(f"{name}: {offered.note}")
            if offered.raised_depth:
                self.raised.append(name)
            self.pubs[name] = self._make_pub(cls, name, offered.profile)
        self.topics = list(self.pubs)
        self.clock_pub: Pub | None = None
        self.generate_clock = self.clock and CLOCK_TOPIC not in self.pubs
        if self.generate_clock:
            from rosgraph_msgs.msg import Clock

            bag_clock = known.get(CLOCK_TOPIC)
            offered = to_rclpy_qos(
                merge_profiles(bag_clock.qos) if bag_clock else None, rel, dur, depth, default=CLOCK_QOS
            )
            self.qos_text[CLOCK_TOPIC + " (generated)"] = offered.text
            self.clock_pub = self._make_pub(Clock, CLOCK_TOPIC, offered.profile)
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

    def _make_pub(self, cls: Any, topic: str, qos: Any) -> Pub:
        pub = Pub(self.create_publisher(cls, topic, qos))
        self._pubs.append(pub)  # flushed (acknowledgements awaited) at the end
        return pub

    # -- playing -------------------------------------------------------------------------------
    def messages(self) -> Iterator[tuple[str, int, bytes]]:
        """(topic, log time, CDR bytes) of the played messages, from start + offset, in log-time order."""
        first_ns = self.index.start_ns + round(self.start_offset * 1e9)
        for topic, t_ns, blob in iter_raw_messages(self.bag_arg, self.topics):
            if t_ns >= first_ns:
                yield topic, t_ns, blob

    def wait_for_matches(self, executor: Any, should_stop: Callable[[], bool]) -> bool:
        """Wait until every played topic has ``wait_for_subscribers`` matched subscriptions."""
        need = self.wait_for_subscribers
        if need <= 0 or not self.topics:
            return True
        started = time.monotonic()
        deadline = started + self.wait_timeout
        while not should_stop():
            missing = {t: p.publisher.get_subscription_count() for t, p in self.pubs.items()}
            missing = {t: n for t, n in missing.items() if n < need}
            if not missing:
                self.extra["subscriber_wait_s"] = round(time.monotonic() - started, 3)
                return True
            if time.monotonic() >= deadline:
                lacking = ", ".join(f"{t} has {n}" for t, n in missing.items())
                self.fail(
                    f"timed out after {self.wait_timeout:g} s waiting for {need} subscriber(s) per topic: {lacking}"
                )
                return False
            executor.spin_once(timeout_sec=0.01)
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
        rate = self.rate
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
                        executor.spin_once(timeout_sec=min(remaining, 0.05))
                        if should_stop():
                            self._end()
                            return
                    self.max_lateness_s = max(self.max_lateness_s, -remaining)
                else:
                    n += 1
                    if n % SPIN_EVERY == 0:
                        executor.spin_once(timeout_sec=0.0)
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
            if not self.loop or wall0 is None:
                break
            last_clock = float("-inf")
        self._end()

    def _end(self) -> None:
        self.play_finished = time.monotonic()
        self.counters.msgs_out = sum(self.counts.values()) + self.clock_count
        self.finish()

    # -- reporting -----------------------------------------------------------------------------
    def startup_text(self) -> str:
        speed = "as fast as possible" if self.rate == 0.0 else f"rate {self.rate:g}"
        qos = ", ".join(f"{t} [{q}]" for t, q in self.qos_text.items())
        text = (
            f"start: playing {self.index.path} ({self.index.duration_s:g} s) from offset {self.start_offset:g} s, "
            f"{speed}{', loop' if self.loop else ''}; topics: {qos or 'none'}"
        )
        if self.wait_for_subscribers:
            text += f"; waiting for {self.wait_for_subscribers} subscriber(s) per topic"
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
        if self.rate > 0:
            text += f", max lateness {s['max_lateness_ms']:.3g} ms"
        if self.loop:
            text += f", {s['passes']} passes"
        if "subscriber_wait_s" in s:
            text += f", waited {s['subscriber_wait_s']:.3g} s for subscribers"
        if "ack_wait_s" in s:
            text += f", {s['ack_wait_s']:.3g} s for acknowledgements"
        if s["ack_stalls"]:
            text += f", {s['ack_stalls']} publisher(s) not acknowledged within {self.ack_timeout:g} s"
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
    """``main()`` of the player (as :func:`halfcar_ros.nodes.common.run_node`): returns the exit code."""
    args = list(sys.argv if argv is None else argv)
    if help_requested(args):
        print(player_usage())
        return EXIT_OK
    try:
        prevalidate_player(args)
        ros_args = parse_ros_args(args)
    except ParamError as exc:
        print(f"{NODE_NAME}: error: {one_line(exc)}", file=sys.stderr, flush=True)
        return EXIT_BAD_INPUT

    context, stop = init_rclpy(args)
    node: Any = None
    executor: Any = None
    code = EXIT_OK
    try:
        node = build_node(NODE_NAME, BagPlayerNode, ros_args, context)
        if node is None:
            return EXIT_BAD_INPUT
        executor = make_executor(context)
        executor.add_node(node)
        node.get_logger().info(node.startup_text())
        node.play(executor, lambda: stop["flag"])
        if stop["flag"]:
            node.extra["stopped_by_signal"] = True
        acked = time.monotonic()
        node.flush(node.ack_timeout)
        node.extra["ack_wait_s"] = round(time.monotonic() - acked, 3)
        code = node.exit_code
        node.get_logger().info(node.summary_text())
        write_summary(node.summary())
    except KeyboardInterrupt:  # a second Ctrl-C during shutdown
        code = EXIT_OK
    except BagError as exc:  # the bag changed or broke while playing
        print(f"{NODE_NAME}: error: {one_line(exc)}", file=sys.stderr, flush=True)
        code = EXIT_FAILED
    finally:
        final_code = EXIT_FAILED if sys.exc_info()[0] is not None else code  # an exception on its way out: 1
        shutdown_quietly(executor, node, context, lambda: final_code, NODE_NAME)
    return code


def main(argv: Sequence[str] | None = None) -> None:
    sys.exit(run(argv))


if __name__ == "__main__":
    main()


__all__ = [
    "FALLBACK_DEPTH",
    "PLAYER_PARAMS",
    "BagPlayerNode",
    "check_topics",
    "index_bag",
    "main",
    "merge_profiles",
    "run",
    "to_rclpy_qos",
]
