"""Shared code of the halfcar_ros nodes: parameters, messages, QoS, the run loops and ``main``.

The nodes are thin rclpy shells over the core (``halfcar_ros.core``); everything they share lives
here:

* **Parameters.** Every node declares every parameter of :data:`halfcar_ros.core.params.SCHEMA`
  with a ``ParameterDescriptor`` (description with the unit and what is allowed, a
  ``FloatingPointRange``/``IntegerRange`` where the schema has bounds, ``read_only``) and builds a
  validated core :class:`~halfcar_ros.core.params.Params` from their values with
  ``params_from_mapping``.  A few node-local parameters that are not part of the physics
  (:data:`NODE_LOCAL`) are declared by their node only.
* **Messages.** Topics are ``std_msgs/msg/Float64MultiArray`` in the layouts of
  :mod:`halfcar_ros.topics`.  The nodes publish and subscribe *serialized* CDR bytes
  (``publish(bytes)``, ``raw=True`` subscriptions): encoding a row is one ``struct.pack`` and
  decoding one ``struct.unpack_from`` (:class:`Codec`), which keeps the Python cost per message at
  one or two microseconds; the plant's and the controller's hot paths work on tuples of floats.
  Every received message is validated (:func:`decode_checked`): the layout label, the number of
  values and that every value is finite; a rejected message is counted by reason.
* **QoS** (:func:`qos_for`): RELIABLE, TRANSIENT_LOCAL, KEEP_LAST :data:`LOCKSTEP_DEPTH`
  (lockstep) or :data:`REALTIME_DEPTH` (realtime).  Nothing is dropped while a reader keeps up,
  and a reader that matches late (discovery on a loaded machine takes seconds) still receives what
  was published before it: the road rows published ahead, the first states, the recorder's first
  second.  A node restarted in realtime receives up to ``REALTIME_DEPTH`` stale messages first:
  the controller answers only the newest state it has, and the plant's command age check turns
  stale answers into passive fallback.  A subscriber requesting VOLATILE is compatible too.
* **Sim time** (lockstep): road_profile, controller and power_monitor have ``use_sim_time`` true.
  The controller's and the power monitor's ROS clock is set from the ``t`` of each
  ``/halfcar/state`` they receive rather than by a ``/clock`` subscription
  (:func:`_sim_time_from_state`: one executor wake-up less per node and step); road_profile, which
  subscribes no state in lockstep, follows the plant's ``/clock`` (every ``clock_publish_every``
  steps) through rclpy's ``TimeSource``.
* **End of run** (:meth:`Pub.wait`): before a node exits it waits until every reliable reader has
  acknowledged everything it published, so the last messages are not lost with the process.
* **main()** (:func:`run_node`): pre-validates ``--params-file`` and ``-p name:=value`` with the
  core loader *before* ``rclpy.init`` (a bad value gives exit code 2 and one line naming the file,
  the parameter and what is allowed, never rclpy's traceback), drives an ``EventsExecutor`` with
  ``spin_once`` in its own loop (lockstep) or a precise wall-clock loop (:class:`RateLoop`,
  realtime), turns SIGINT/SIGTERM into a clean stop (exit 0, summary printed) and logs one
  start-up and one shutdown summary line.  With the environment variable
  ``HALFCAR_SUMMARY_DIR`` set, the summary is also written to ``<dir>/<node>.summary.json``
  (``run_graph`` uses that).
"""

from __future__ import annotations

import contextlib
import ctypes
import faulthandler
import gc
import json
import math
import os
import re
import signal
import struct
import sys
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from struct import error as struct_error
from typing import Any

import numpy as np
import yaml

from halfcar_ros.core.params import (
    ALGORITHMS,
    ROS_BUILTIN_PARAMETERS,
    SCHEMA,
    SPECS,
    ParamError,
    Params,
    ParamSpec,
    ParamValue,
    closest_name,
    dump_params_yaml,
    params_from_mapping,
    read_params_file,
)
from halfcar_ros.nodes.middleware import profile_limit_warning, use_halfcar_dds_profile
from halfcar_ros.topics import GRAPH_QOS, LAYOUTS, PARAMETERS_TOPIC, FloatArray, TopicLayout

#: Exit codes: bad input (parameters, files) as argparse uses; a run that failed.
EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2

#: lockstep QoS history depth (messages kept by each writer for late or slow readers).
LOCKSTEP_DEPTH = GRAPH_QOS["lockstep"].depth
#: realtime QoS history depth.
REALTIME_DEPTH = GRAPH_QOS["realtime"].depth
#: lockstep: how long the plant waits for its peers (subscribers, the first road row, a command
#: publisher) before step 0; process start-up and discovery on a loaded machine take seconds.
STARTUP_TIMEOUT_S = 60.0
#: how long a node waits at the end of a run for its last messages to be acknowledged.
FINAL_ACK_TIMEOUT_S = 5.0
#: Topic of the status events (std_msgs/String, one JSON object per event).
STATUS_TOPIC = "/halfcar/status"
SUMMARY_DIR_ENV = "HALFCAR_SUMMARY_DIR"


# ---------------------------------------------------------------------------------------------
# Parameters
# ---------------------------------------------------------------------------------------------
#: SCHED_FIFO priority the plant takes by default in realtime mode (``sched_fifo_priority`` -1);
#: the controller takes one less (the plant's tick preempts it, not the other way round).
AUTO_FIFO_PRIORITY = 50
AUTO_FIFO_BY_NODE = {"plant_simulator": AUTO_FIFO_PRIORITY, "controller": AUTO_FIFO_PRIORITY - 1}


def _auto_fifo(node: str) -> ParamSpec:
    return ParamSpec(
        "sched_fifo_priority",
        -1,
        "",
        "run the process under SCHED_FIFO at this priority (1..99; 0: normal scheduling; -1: auto, "
        f"{AUTO_FIFO_BY_NODE[node]} in realtime mode and normal scheduling in lockstep); needs CAP_SYS_NICE, "
        "else one log line and normal scheduling",
        low=-1,
        high=99,
    )


_PLANT_FIFO = _auto_fifo("plant_simulator")

#: Node-local parameters, declared by their node only (they are not physics and not in SCHEMA).
NODE_LOCAL: dict[str, tuple[ParamSpec, ...]] = {
    "controller": (
        _auto_fifo("controller"),
        ParamSpec(
            "algorithm",
            "",
            "",
            "alias of controller.algorithm that wins when set; empty: use controller.algorithm",
            choices=ALGORITHMS,
        ),
    ),
    "plant_simulator": (
        _PLANT_FIFO,
        ParamSpec(
            "wait_for_subscribers",
            -1,
            "",
            "number of /halfcar/state subscribers to wait for before step 0 (-1: the graph's own, i.e. "
            "controller and power_monitor, and road_profile in realtime; run_graph adds the recorder)",
            low=-1,
            high=1000,
        ),
        ParamSpec(
            "clock_publish_every",
            25,
            "",
            "lockstep: publish /clock at every this many steps (and at the final step); 1: every step",
            low=1,
            high=1_000_000,
        ),
    ),
}


def check_local(spec: ParamSpec, value: object, source: str) -> ParamValue:
    """Check a node-local value; an empty string is allowed for a string alias (means "unset")."""
    if spec.kind is str and value == "":
        return ""
    return spec.check(value, source)


def node_specs(node_name: str) -> tuple[ParamSpec, ...]:
    """Every parameter the node declares: the whole SCHEMA plus its node-local ones."""
    return SCHEMA + NODE_LOCAL.get(node_name, ())


def descriptor_for(spec: ParamSpec) -> Any:
    """The rclpy ``ParameterDescriptor`` of a schema parameter (units, allowed values, ranges)."""
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType

    types = {
        bool: ParameterType.PARAMETER_BOOL,
        int: ParameterType.PARAMETER_INTEGER,
        float: ParameterType.PARAMETER_DOUBLE,
        str: ParameterType.PARAMETER_STRING,
    }
    unit = f" [{spec.unit}]" if spec.unit else ""
    desc = ParameterDescriptor(
        name=spec.name,
        type=types[spec.kind],
        description=f"{spec.description}{unit}; allowed: {spec.allowed()}",
        read_only=spec.read_only,
    )
    if spec.choices is not None:
        desc.additional_constraints = "one of: " + ", ".join(repr(c) for c in spec.choices)
    if spec.kind is float and (spec.low is not None or spec.high is not None):
        # ROS ranges are closed; open bounds (e.g. "> 0") are enforced by the core check.
        big = sys.float_info.max
        desc.floating_point_range = [
            FloatingPointRange(
                from_value=float(spec.low) if spec.low is not None else -big,
                to_value=float(spec.high) if spec.high is not None else big,
                step=0.0,
            )
        ]
    if spec.kind is int and (spec.low is not None or spec.high is not None):
        desc.integer_range = [
            IntegerRange(
                from_value=int(spec.low) if spec.low is not None else -(2**63),
                to_value=int(spec.high) if spec.high is not None else 2**63 - 1,
                step=1,
            )
        ]
    return desc


def declare_parameters(node: Any, node_name: str) -> None:
    """Declare every parameter of ``node_name`` on the rclpy ``node`` with its descriptor."""
    for spec in node_specs(node_name):
        node.declare_parameter(spec.name, spec.default, descriptor_for(spec))


def params_from_node(node: Any, source: str, base_dir: Path | None = None) -> tuple[Params, dict[str, ParamValue]]:
    """The node's validated core ``Params`` and its node-local values (``{name: value}``)."""
    values: dict[str, object] = {spec.name: node.get_parameter(spec.name).value for spec in SCHEMA}
    local: dict[str, ParamValue] = {}
    for spec in NODE_LOCAL.get(node.get_name(), ()):
        local[spec.name] = check_local(spec, node.get_parameter(spec.name).value, source)
    _apply_aliases(values, local)
    return params_from_mapping(values, source, base_dir=base_dir), local


def _apply_aliases(values: dict[str, object], local: Mapping[str, object]) -> None:
    algorithm = local.get("algorithm")
    if isinstance(algorithm, str) and algorithm:
        values["controller.algorithm"] = algorithm


@dataclass
class RosArgs:
    """What this package reads from ``--ros-args``: params files and ``-p name:=value`` overrides."""

    params_files: list[str] = field(default_factory=list)
    overrides: dict[str, object] = field(default_factory=dict)
    #: ``-p node:name:=value`` overrides, by node name
    node_overrides: dict[str, dict[str, object]] = field(default_factory=dict)


def parse_ros_args(argv: Sequence[str]) -> RosArgs:
    """Find ``--params-file FILE`` and ``-p|--param [node:]name:=value`` inside ``--ros-args`` sections.

    Values are parsed as YAML, as rcl does (``3`` is an integer, ``3.0`` a double).  The nodes take
    no arguments of their own but ``-h``/``--help``: any other argument outside ``--ros-args``
    (``argv[0]`` aside) is a :class:`ParamError`, not silently ignored.
    """
    out = RosArgs()
    in_ros = False
    i = 1
    args = list(argv)
    while i < len(args):
        arg = args[i]
        if arg == "--ros-args":
            in_ros = True
        elif arg == "--":
            in_ros = False
        elif not in_ros and arg not in ("-h", "--help"):
            raise ParamError(
                "<command line>",
                "",
                f"unknown argument '{arg}'; allowed: -h/--help, and after --ros-args: --params-file FILE, "
                "-p [node:]name:=value",
            )
        elif in_ros and arg in ("--params-file", "-p", "--param") and i + 1 == len(args):
            raise ParamError("<command line>", arg, "nothing after it; allowed: --params-file FILE, -p name:=value")
        elif in_ros and arg == "--params-file":
            out.params_files.append(args[i + 1])
            i += 1
        elif in_ros and arg in ("-p", "--param"):
            name, sep, text = args[i + 1].partition(":=")
            if not sep or not text:
                raise ParamError("<command line>", args[i + 1], "expected -p name:=value (a value after :=)")
            node, colon, param = name.rpartition(":")
            if colon:
                out.node_overrides.setdefault(node, {})[param] = parse_value(text)
            else:
                out.overrides[name] = parse_value(text)
            i += 1
        i += 1
    return out


def parse_value(text: str) -> object:
    """A ``-p name:=value`` value as rcl types it: YAML, and ``1e-07`` (no dot) is a double too."""
    if text == "":
        return ""
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        return text
    if isinstance(value, str):
        try:
            return float(text)
        except ValueError:
            return value
    return value


def format_override(value: object) -> str:
    """A parameter value as ``-p name:=value`` text that rcl types the same way (doubles keep a dot)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        text = repr(value)
        return text if any(c in text for c in ".einf") else text + ".0"
    return str(value)


def prevalidate(node_name: str, ros_args: RosArgs) -> tuple[Params, dict[str, object]]:
    """Validate the params files and overrides as rclpy will apply them; raise ``ParamError``.

    rcl's precedence: the node's own values (its section of each params file, then
    ``-p node:name:=value``) win over the wildcard ones (``/**`` of each file, then
    ``-p name:=value``); within each, later wins.  Each value is checked against its spec naming
    the file (or the command line) it came from.  A relative ``road.csv_path`` is resolved against
    the directory of the file that sets it.  Returns the core parameters and the node-local values.
    """
    cli = "<command line -p>"
    wildcard: dict[str, tuple[object, str]] = {}
    specific: dict[str, tuple[object, str]] = {}
    for path in ros_args.params_files:
        read_params_file(path, node=node_name)  # validates the file's structure
        every, own = _file_sections(path, node_name)
        wildcard.update((name, (value, path)) for name, value in every.items())
        specific.update((name, (value, path)) for name, value in own.items())
    wildcard.update((name, (value, cli)) for name, value in ros_args.overrides.items())
    specific.update((name, (value, cli)) for name, value in ros_args.node_overrides.get(node_name, {}).items())
    merged = {name: entry for name, entry in {**wildcard, **specific}.items() if name not in ROS_BUILTIN_PARAMETERS}
    local_specs = {spec.name: spec for spec in NODE_LOCAL.get(node_name, ())}
    flat: dict[str, object] = {}
    local: dict[str, object] = {}
    for name, (value, src) in merged.items():
        if name in local_specs:
            local[name] = check_local(local_specs[name], value, src)
        elif name in SPECS:
            flat[name] = SPECS[name].check(value, src)
        else:
            hint = closest_name(name, [*SPECS, *local_specs])
            raise ParamError(
                src, name, "unknown parameter" + (f"; did you mean '{hint}'?" if hint else "; see README 'Parameters'")
            )
    base_dir: Path | None = None
    csv = merged.get("road.csv_path")
    if csv is not None and csv[1] != cli:
        base_dir = Path(csv[1]).resolve().parent
    source = ros_args.params_files[-1] if ros_args.params_files else (cli if merged else "<defaults>")
    _apply_aliases(flat, local)
    return params_from_mapping(flat, source, base_dir=base_dir), local


def _file_sections(path: str, node_name: str) -> tuple[dict[str, object], dict[str, object]]:
    """The flattened ``/**`` section and the node's own section of a (valid) params file."""
    from halfcar_ros.core.params import _flatten

    document = yaml.safe_load(Path(path).read_text(encoding="utf-8")) or {}
    every: dict[str, object] = {}
    own: dict[str, object] = {}
    for key, section in document.items():
        body = (section or {}).get("ros__parameters") or {}
        if str(key) == "/**":
            every.update(_flatten(body, "", path))
        elif str(key).lstrip("/") == node_name:
            own.update(_flatten(body, "", path))
    return every, own


# ---------------------------------------------------------------------------------------------
# Messages
# ---------------------------------------------------------------------------------------------
class MessageRejectedError(ValueError):
    """A received message that is not valid; ``reason`` is a short counter key."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


class Codec:
    """Fast encode/validate-decode of one layout's serialized messages (cached per layout).

    The hot paths (plant and controller in lockstep, ~2 us per message) work on tuples of Python
    floats (:meth:`decode_values`, :meth:`encode_values`): the CDR prefix (header, layout label,
    sizes) is compared in one ``startswith`` (and, only if that fails, as byte slices that skip the
    alignment padding bytes, which serializers need not zero), the values are one
    ``struct.unpack_from``, and finiteness is one ``sum``: ``s - s`` is 0.0 for a finite sum and NaN
    for any NaN or infinite value (a finite row whose sum overflows is checked value by value).
    :meth:`decode` and :meth:`encode` are the same on numpy rows.
    """

    def __init__(self, layout: TopicLayout) -> None:
        self.layout = layout
        self.prefix = layout.cdr_prefix
        self.offset = len(self.prefix)
        self.width = self.offset + 8 * layout.size
        self.values_struct = struct.Struct(f"<{layout.size}d")
        mask = layout.cdr_prefix_mask.tolist()
        segments: list[tuple[int, int, bytes]] = []
        i = 0
        while i < len(mask):
            if mask[i]:
                j = i
                while j < len(mask) and mask[j]:
                    j += 1
                segments.append((i, j, self.prefix[i:j]))
                i = j
            else:
                i += 1
        self.segments = tuple(segments)

    def encode(self, row: FloatArray) -> bytes:
        if row.dtype != np.float64 or row.shape != (self.layout.size,):
            return self.layout.encode(row)
        return self.prefix + row.tobytes()

    def encode_values(self, values: Sequence[float]) -> bytes:
        """Serialized message of ``values`` (exactly ``layout.size`` floats; ``struct.error`` otherwise)."""
        return self.prefix + self.values_struct.pack(*values)

    def decode(self, blob: bytes) -> FloatArray:
        """The row of a valid message as a new numpy array; :class:`MessageRejectedError` otherwise."""
        return np.array(self.decode_values(blob), dtype=np.float64)

    def decode_values(self, blob: bytes) -> tuple[float, ...]:
        """The values of a valid message; :class:`MessageRejectedError` otherwise."""
        layout = self.layout
        if len(blob) == self.width and (
            blob.startswith(self.prefix) or all(blob[a:b] == ref for a, b, ref in self.segments)
        ):
            values: tuple[float, ...] = self.values_struct.unpack_from(blob, self.offset)
        else:
            from halfcar_ros.topics import decode_float64_multi_array

            try:
                label, row = decode_float64_multi_array(bytes(blob))
            except (ValueError, UnicodeDecodeError, IndexError, struct_error) as exc:
                raise MessageRejectedError("malformed", f"{layout.name}: {exc}") from None
            if label != layout.label:
                shown = label if len(label) < 60 else label[:57] + "..."
                raise MessageRejectedError(
                    "wrong_label", f"{layout.name}: layout label '{shown}', expected '{layout.label}'"
                )
            if row.shape != (layout.size,):
                raise MessageRejectedError("wrong_length", f"{layout.name}: {row.size} values, expected {layout.size}")
            values = tuple(row.tolist())
        total = sum(values)
        if total - total != 0.0 and not all(map(math.isfinite, values)):
            bad = [name for name, value in zip(layout.fields, values, strict=True) if not math.isfinite(value)]
            raise MessageRejectedError("non_finite", f"{layout.name}: non-finite value in {', '.join(bad)}")
        return values


_CODECS: dict[str, Codec] = {}


def codec(layout: TopicLayout) -> Codec:
    """The cached :class:`Codec` of ``layout``."""
    found = _CODECS.get(layout.label)
    if found is None or found.layout != layout:
        found = _CODECS[layout.label] = Codec(layout)
    return found


def encode_row(layout: TopicLayout, row: FloatArray | Sequence[float]) -> bytes:
    """Serialized CDR bytes of one ``Float64MultiArray`` message of ``layout`` (publish with ``publish(bytes)``)."""
    return codec(layout).encode(np.asarray(row, dtype=np.float64))


def encode_values(layout: TopicLayout, values: Sequence[float]) -> bytes:
    """Serialized CDR bytes of one message of ``layout`` from a sequence of exactly ``layout.size`` floats."""
    return codec(layout).encode_values(values)


def decode_checked(layout: TopicLayout, blob: bytes) -> FloatArray:
    """Decode a serialized message of ``layout``; raise :class:`MessageRejectedError` unless it is valid.

    Valid: ``layout.dim[0].label`` equals the layout's label, exactly ``layout.size`` values, all
    finite.
    """
    return codec(layout).decode(blob)


def row_to_msg(layout: TopicLayout, row: FloatArray | Sequence[float]) -> Any:
    """A ``std_msgs/msg/Float64MultiArray`` message object of ``layout`` (for tests and tools)."""
    import array

    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=layout.label, size=layout.size, stride=layout.size)]
    msg.layout.data_offset = 0
    msg.data = array.array("d", np.asarray(row, dtype=np.float64).tobytes())
    return msg


def msg_to_row(layout: TopicLayout, msg: Any) -> FloatArray:
    """Validate a ``Float64MultiArray`` message object and return its values (raise :class:`MessageRejectedError`)."""
    dims = msg.layout.dim
    if not dims or dims[0].label != layout.label:
        raise MessageRejectedError("wrong_label", f"{layout.name}: layout label '{dims[0].label if dims else ''}'")
    row = np.array(msg.data, dtype=np.float64)
    if row.shape != (layout.size,):
        raise MessageRejectedError("wrong_length", f"{layout.name}: {row.size} values, expected {layout.size}")
    if not np.isfinite(row).all():
        raise MessageRejectedError("non_finite", f"{layout.name}: non-finite value")
    return row


# ---------------------------------------------------------------------------------------------
# QoS and flow control
# ---------------------------------------------------------------------------------------------
def qos_for(mode: str) -> Any:
    """The QoS of every /halfcar/* topic and /clock in ``mode``: :data:`halfcar_ros.topics.GRAPH_QOS`."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    spec = GRAPH_QOS["lockstep" if mode == "lockstep" else "realtime"]
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST if spec.history == "keep_last" else HistoryPolicy.KEEP_ALL,
        depth=spec.depth,
        reliability=ReliabilityPolicy.RELIABLE if spec.reliability == "reliable" else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL
        if spec.durability == "transient_local"
        else DurabilityPolicy.VOLATILE,
    )


#: realtime: history depth of a reader that only ever uses the newest message (:func:`latest_only_qos`).
LATEST_ONLY_DEPTH = 10


def latest_only_qos() -> Any:
    """RELIABLE, TRANSIENT_LOCAL, KEEP_LAST :data:`LATEST_ONLY_DEPTH`: a realtime reader that uses the newest message.

    The realtime controller's states.  With the graph's depth (``REALTIME_DEPTH``) a controller
    started or restarted mid-run was handed up to 10 s of old states and took every one of them
    through a Python callback before it reached the fresh ones; with depth 10 the middleware keeps
    only the newest.  Still TRANSIENT_LOCAL (VOLATILE was tried): a controller that matches the
    plant late must still receive the final state, or it never ends.
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=LATEST_ONLY_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


class Pub:
    """A publisher of serialized messages: ``publish_row`` encodes with the layout's :class:`Codec`.

    ``wait(timeout)`` waits until every reliable reader has acknowledged what was sent (used at
    the end of a run).  Periodic flow control (waiting for acknowledgements every few hundred
    messages) was measured and dropped: across processes Fast DDS acknowledges on its heartbeat
    period, so each wait cost up to ~0.5 s; in lockstep the plant's gating already keeps the
    controller within one step, and any other reader has :data:`LOCKSTEP_DEPTH` messages of slack.
    """

    def __init__(self, publisher: Any, layout: TopicLayout | None = None) -> None:
        self.publisher = publisher
        self.topic = str(publisher.topic_name)
        self.codec = codec(layout) if layout is not None else None
        self.count = 0
        self.stalls = 0

    def publish(self, blob: Any) -> None:
        """Publish serialized bytes (the graph's rows) or a message object (e.g. a ``String``)."""
        self.publisher.publish(blob)
        self.count += 1

    def publish_row(self, row: FloatArray) -> None:
        assert self.codec is not None
        self.publisher.publish(self.codec.encode(row))
        self.count += 1

    def publish_values(self, values: Sequence[float]) -> None:
        """Publish one row given as ``layout.size`` Python floats (the hot paths)."""
        assert self.codec is not None
        self.publisher.publish(self.codec.encode_values(values))
        self.count += 1

    def wait(self, timeout_s: float) -> bool:
        from rclpy.duration import Duration

        ok = bool(self.publisher.wait_for_all_acked(Duration(nanoseconds=int(timeout_s * 1e9))))
        if not ok:
            self.stalls += 1
        return ok


# ---------------------------------------------------------------------------------------------
# The node base class
# ---------------------------------------------------------------------------------------------
@dataclass
class Counters:
    """What a node reports at shutdown."""

    msgs_in: int = 0
    msgs_out: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    deadline_misses: int = 0

    def reject(self, reason: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())


def make_node_class() -> type:
    """The rclpy ``Node`` subclass shared by the nodes (built lazily so this module imports without rclpy)."""
    global _HalfcarNode
    if _HalfcarNode is not None:
        return _HalfcarNode
    from rclpy.node import Node
    from rclpy.time import Time
    from std_msgs.msg import String

    class HalfcarNode(Node):  # type: ignore[misc]
        """Base of the four nodes: parameters, counters, status events, summary, done/exit code."""

        NODE_NAME = "halfcar"
        #: lockstep: follow the plant's /clock (every node but the plant).
        USE_SIM_TIME_IN_LOCKSTEP = True
        #: lockstep sim time from the ``t`` of the states received instead of ``/clock``
        #: (:func:`_sim_time_from_state`; only for a node that subscribes ``/halfcar/state``).
        SIM_TIME_FROM_STATE = True
        #: realtime: busy-wait this long before each tick of the RateLoop (0: sleep only).
        BUSY_WAIT_S = 0.0
        #: publish this node's parameters once on ``topics.PARAMETERS_TOPIC`` (the graph's four nodes).
        ANNOUNCES_PARAMETERS = False

        def __init__(
            self,
            *,
            context: Any = None,
            params_source: str | None = None,
            base_dir: Path | None = None,
            parameter_overrides: list[Any] | None = None,
        ) -> None:
            super().__init__(self.NODE_NAME, context=context, parameter_overrides=parameter_overrides)
            declare_parameters(self, self.NODE_NAME)
            self.params, self.local_params = params_from_node(
                self, params_source or f"node '{self.NODE_NAME}' parameters", base_dir
            )
            self.mode = self.params.sim.mode
            self.lockstep = self.mode == "lockstep"
            self.h = self.params.sim.dt
            self.n_steps = self.params.sim.steps
            self.qos = qos_for(self.mode)
            self.counters = Counters()
            self.done = False
            self.exit_code = EXIT_OK
            self.error: str | None = None
            self.wall_started = time.monotonic()
            self.wall_finished: float | None = None
            self.cpu_started = time.process_time()
            self.cpu_first_message: float | None = None
            self.cpu_finished: float | None = None
            self.extra: dict[str, Any] = {}
            self._pubs: list[Pub] = []
            self._status = self.create_publisher(String, STATUS_TOPIC, 100)
            if self.ANNOUNCES_PARAMETERS:
                self.announce_parameters()
            self._status_sent = 0
            self._last_k: dict[str, int] = {}
            self.rate_loop: RateLoop | None = None
            self._sim_clock: Any = None
            self._poll_node: Any = None
            self._pending_sim_t: float | None = None
            self._fast_log: Callable[[str, str], None] | None = None
            if self.lockstep and self.USE_SIM_TIME_IN_LOCKSTEP:
                from rclpy.parameter import Parameter

                self.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, True)])
                if self.SIM_TIME_FROM_STATE:
                    self._sim_clock = _sim_time_from_state(self)

        # -- helpers -------------------------------------------------------------------------
        def log(self, severity: str, message: str) -> None:
            """Log ``message`` at ``severity`` (info, warning, error) in ~10 us (see :func:`fast_logger`)."""
            emit = self._fast_log
            if emit is None:
                emit = self._fast_log = fast_logger(self.get_logger())
            emit(severity, message)

        def publisher(self, topic: str, msg_type: Any = None) -> Pub:
            """A publisher of serialized ``Float64MultiArray`` bytes (``publish_row``) on ``topic``."""
            if msg_type is None:
                from std_msgs.msg import Float64MultiArray

                msg_type = Float64MultiArray
            pub = Pub(self.create_publisher(msg_type, topic, self.qos), LAYOUTS.get(topic))
            self._pubs.append(pub)
            return pub

        def subscribe(
            self, layout: TopicLayout, callback: Callable[[Any], None], qos: Any = None, values: bool = False
        ) -> Any:
            """A raw subscription whose messages are validated, counted, and handed on (QoS: the graph's).

            The callback gets a numpy row, or with ``values`` a tuple of floats (the hot paths).
            """
            from std_msgs.msg import Float64MultiArray

            on_message = self._message_handler(layout, callback, values)
            return self.create_subscription(
                Float64MultiArray, layout.name, on_message, self.qos if qos is None else qos, raw=True
            )

        def polled_subscription(
            self, layout: TopicLayout, callback: Callable[[Any], None], values: bool = False
        ) -> Polled:
            """Like :meth:`subscribe`, but outside the executor: :meth:`Polled.poll` hands on what has arrived.

            The subscription belongs to a helper node (``<node>_poll``, no parameter services, no
            rosout) that is added to no executor, so a message costs no executor wake-up and no
            callback dispatch until the node takes it; for an observer that needs the messages in
            bursts (every few ms) rather than one by one.  The helper is destroyed with the node.
            """
            from std_msgs.msg import Float64MultiArray

            handler = self._message_handler(layout, callback, values, sim_time_per_message=False)
            sub = self.untaken_reader(Float64MultiArray, layout.name, self.qos)
            return Polled(sub, handler, self._apply_sim_time)

        def untaken_reader(self, msg_type: Any, topic: str, qos: Any) -> Any:
            """A raw subscription outside the executor, read with :func:`take_messages` (the polled readers').

            It belongs to a helper node (``<node>_poll``, no parameter services, no rosout) that is
            added to no executor; the helper is destroyed with the node.
            """
            from rclpy.node import Node as RclpyNode

            if self._poll_node is None:
                self._poll_node = RclpyNode(
                    f"{self.get_name()}_poll", context=self.context, start_parameter_services=False, enable_rosout=False
                )
            return self._poll_node.create_subscription(msg_type, topic, _ignore_message, qos, raw=True)

        def destroy_node(self) -> None:
            poll_node, self._poll_node = self._poll_node, None
            if poll_node is not None:
                poll_node.destroy_node()
            super().destroy_node()

        def _message_handler(
            self,
            layout: TopicLayout,
            callback: Callable[[Any], None],
            values: bool = False,
            sim_time_per_message: bool = True,
        ) -> Callable[[bytes], None]:
            """The raw-message callback: count, validate, hand on, and (``SIM_TIME_TOPIC``) move the sim time.

            A polled subscription (``sim_time_per_message`` False) moves the sim time once per
            poll, to the newest state taken (:meth:`_apply_sim_time`): setting it costs ~5 us.
            """
            decode = codec(layout).decode_values if values else codec(layout).decode
            clock = self._sim_clock if layout.name == SIM_TIME_TOPIC else None

            def on_message(blob: bytes) -> None:
                self.counters.msgs_in += 1
                if self.cpu_first_message is None:
                    self.cpu_first_message = time.process_time()
                try:
                    row = decode(blob)
                except MessageRejectedError as exc:
                    self.reject(exc.reason, exc.detail)
                    return
                callback(row)
                if clock is not None:  # after the callback: the controller's command goes out ~5 us sooner
                    if sim_time_per_message:
                        clock.set_ros_time_override(Time(nanoseconds=round(float(row[0]) * 1e9)))
                    else:
                        self._pending_sim_t = float(row[0])

            return on_message

        def _apply_sim_time(self) -> None:
            """Set the sim time to the newest state a poll took, if any (see :meth:`_message_handler`)."""
            t, self._pending_sim_t = self._pending_sim_t, None
            if t is not None and self._sim_clock is not None:
                self._sim_clock.set_ros_time_override(Time(nanoseconds=round(t * 1e9)))

        def accept_index(self, layout: TopicLayout, row: Sequence[float] | FloatArray) -> int | None:
            """The step index of a valid row, or None (rejected) if it is out of order or repeated.

            Indices must increase; in lockstep they must increase by exactly one (first 0), and
            never exceed the run's N.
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
                self.status("rejected", reason=reason, count=n, detail=detail)

        def announce_parameters(self) -> None:
            """Publish this node's effective core parameters on ``PARAMETERS_TOPIC`` (latched; see topics.py)."""
            from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

            qos = QoSProfile(
                depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
            )
            pub = Pub(self.create_publisher(String, PARAMETERS_TOPIC, qos))
            self._pubs.append(pub)  # the end of the run waits for its acknowledgement too
            # "role": the node's kind, whatever its name was remapped to (-r __node:=...)
            body = {"node": self.get_name(), "role": self.NODE_NAME, "params_yaml": dump_params_yaml(self.params)}
            pub.publish(String(data=json.dumps(body)))

        def status(self, event: str, **fields: Any) -> None:
            """Publish one status event (JSON) on /halfcar/status."""
            from std_msgs.msg import String

            if self._status_sent > 10000:
                return
            self._status_sent += 1
            body = {"node": self.get_name(), "event": event, **fields}
            with contextlib.suppress(Exception):
                self._status.publish(String(data=json.dumps(body, default=float)))

        def fail(self, message: str) -> None:
            """End the run with an error (exit code 1)."""
            if self.done:
                return
            self.error = message
            self.exit_code = EXIT_FAILED
            self.log("error", message)
            self.status("error", message=message)
            self.finish()

        def finish(self) -> None:
            """Mark the node done (the run loop stops and shuts down)."""
            if not self.done:
                self.done = True
                self.wall_finished = time.monotonic()
                self.cpu_finished = time.process_time()

        def flush(self, timeout_s: float = FINAL_ACK_TIMEOUT_S) -> bool:
            """Wait until every reliable reader has acknowledged everything published."""
            deadline = time.monotonic() + timeout_s
            ok = True
            for pub in self._pubs:
                ok = pub.wait(max(0.0, deadline - time.monotonic())) and ok
            return ok

        # -- to be specialised ---------------------------------------------------------------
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
            end = self.wall_finished if self.wall_finished is not None else time.monotonic()
            cpu_end = self.cpu_finished if self.cpu_finished is not None else time.process_time()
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
                "wall_time_s": round(end - self.wall_started, 6),
                # CPU time of the whole process (every thread; in one process: every node) since
                # the node was created, to its end: the cost that competes for the cores
                "cpu_time_s": round(cpu_end - self.cpu_started, 6),
                # the same from the first message received (start-up and discovery left out)
                "cpu_time_running_s": round(cpu_end - (self.cpu_first_message or cpu_end), 6),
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

    _HalfcarNode = HalfcarNode
    return HalfcarNode


_HalfcarNode: type | None = None


_SEVERITY = {"debug": 10, "info": 20, "warning": 30, "error": 40, "fatal": 50}


def fast_logger(logger: Any) -> Callable[[str, str], None]:
    """``emit(severity, message)`` for an rclpy logger, through rcutils directly.

    ``RcutilsLogger.info()`` finds its caller with ``inspect.getframeinfo``, which reads the source
    file: measured 0.5 ms per call, up to 21 ms -- in a 1 kHz loop every progress line was a
    deadline miss.  This calls the same rcutils function that ``RcutilsLogger.log`` ends in
    (console, ``/rosout``, log file, the logger's level applied) with a fixed caller (this
    module), ~10 us.  Falls back to the logger's own methods if rclpy's internals differ.
    """
    try:
        from rclpy.impl.implementation_singleton import rclpy_implementation

        c_log = rclpy_implementation.rclpy_logging_rcutils_log
    except (ImportError, AttributeError):  # pragma: no cover - another rclpy
        c_log = None
    name = str(logger.name)

    def emit(severity: str, message: str) -> None:
        if c_log is None:
            getattr(logger, severity)(message)
        else:
            c_log(_SEVERITY[severity], name, message, "log", __file__, 0)

    return emit


def _ignore_message(_blob: bytes) -> None:
    """Callback of a polled subscription (never called: its node is in no executor)."""


def take_messages(subscription: Any, limit: int = 0) -> Iterator[tuple[bytes, dict[str, Any]]]:
    """``(serialized message, message info)`` of what a raw subscription has received, in order.

    At most ``limit`` messages if > 0; stops early if the subscription is gone or the context
    shut down.  The info has the middleware's ``received_timestamp`` [ns, wall clock].
    """
    handle = subscription.handle
    msg_type = subscription.msg_type
    taken = 0
    while taken < limit or not limit:
        try:
            with handle:
                info = handle.take_message(msg_type, True)
        except Exception:  # the subscription is gone or the context shut down
            return
        if info is None:
            return
        taken += 1
        yield info[0], info[1]


#: The graph's own readers of a topic (node names; a ``<name>_poll`` helper counts as ``<name>``).
#: An observer of the topic (power_monitor, road_profile in realtime, the recorder) creates its
#: reader only after these have been discovered (:class:`ReaderOrderGate`): a Fast DDS writer
#: delivers a sample to its matched readers one after the other, in the order it matched them.
#: Measured (lockstep, one process per node, 2 cores): 345 us per step when the plant had matched
#: the controller's state reader before the power monitor's, 380-390 us the other way round; in a
#: two-process ping-pong with one more reader, 15 us per round trip.
FIRST_READERS: dict[str, tuple[str, ...]] = {
    "/halfcar/state": ("controller",),
    "/halfcar/command": ("plant_simulator",),
    "/halfcar/road": ("plant_simulator",),
}
#: How long after the first readers and the writer are seen an observer subscribes [s] (the writer
#: discovers the same readers at about the same time; this is its slack to match them first).
READER_ORDER_MARGIN_S = 0.3
#: An observer subscribes anyway after this long without the first readers (one log line) [s].
READER_ORDER_TIMEOUT_S = 5.0


class ReaderOrderGate:
    """Whether an observer may create its reader of ``topic`` yet (see :data:`FIRST_READERS`).

    ``ready()`` is true once a writer of the topic and every reader named in ``first`` have been
    discovered, for :data:`READER_ORDER_MARGIN_S`; or after ``timeout_s`` (``timed_out`` is then
    true).  Pure graph introspection: no message is exchanged.
    """

    def __init__(
        self,
        node: Any,
        topic: str,
        first: Sequence[str] | None = None,
        margin_s: float = READER_ORDER_MARGIN_S,
        timeout_s: float = READER_ORDER_TIMEOUT_S,
    ) -> None:
        self.node = node
        self.topic = topic
        self.first = tuple(FIRST_READERS.get(topic, ()) if first is None else first)
        self.margin_s = margin_s
        self.timeout_s = timeout_s
        self.started = time.monotonic()
        self.seen: float | None = None
        self.timed_out = False
        self._checked = -1.0

    def waited_text(self) -> str:
        """One line for the log: after whose readers the observer subscribed, and how long it waited."""
        waited = time.monotonic() - self.started
        if self.timed_out:
            missing = " / ".join(self.missing()) or "first readers"
            return (
                f"still missing on {self.topic} after {self.timeout_s:g} s: {missing}; "
                "subscribed anyway (the writer may deliver to this reader first)"
            )
        if not self.first:
            return f"subscribed {self.topic} ({waited:.2f} s after start)"
        return f"subscribed {self.topic} after {', '.join(self.first)}'s reader ({waited:.2f} s)"

    def missing(self) -> list[str]:
        """What has not been discovered yet: 'a writer' and/or the first readers' node names."""
        missing = [] if self.node.count_publishers(self.topic) >= 1 else ["a writer"]
        if self.first:
            infos = self.node.get_subscriptions_info_by_topic(self.topic)
            names = {info.node_name.removesuffix("_poll") for info in infos}
            missing += [name for name in self.first if name not in names]
        return missing

    def ready(self) -> bool:
        """Whether the observer may subscribe now (graph introspection at most every 20 ms)."""
        now = time.monotonic()
        if not self.first:
            return True
        if now - self._checked < 0.02:
            return False
        self._checked = now
        if self.missing():
            self.seen = None
            if now - self.started >= self.timeout_s:
                self.timed_out = True
                return True
            return False
        if self.seen is None:
            self.seen = now
        return now - self.seen >= self.margin_s


class Polled:
    """A subscription taken by hand (see ``HalfcarNode.polled_subscription``)."""

    def __init__(
        self, subscription: Any, handler: Callable[[bytes], None], after: Callable[[], None] | None = None
    ) -> None:
        self.subscription = subscription
        self.handler = handler
        self.after = after

    def poll(self, limit: int = 0) -> int:
        """Hand the messages received so far (at most ``limit`` of them if > 0) to the handler, in order.

        Returns the number taken; ``after()`` runs once at the end if any was.
        """
        handler = self.handler
        taken = 0
        for blob, _info in take_messages(self.subscription, limit):
            taken += 1
            handler(blob)
        if taken and self.after is not None:
            self.after()
        return taken

    def get_publisher_count(self) -> int:
        return int(self.subscription.get_publisher_count())


#: lockstep: the topic whose ``t`` field drives the sim time of the nodes that use it (see
#: :func:`_sim_time_from_state`).
SIM_TIME_TOPIC = "/halfcar/state"


def _sim_time_from_state(node: Any) -> Any:
    """lockstep sim time without a ``/clock`` subscription: the node's clock, or None (keep /clock).

    ``use_sim_time`` is true and the node's ROS clock runs on sim time, but it is set from the
    ``t`` of every ``/halfcar/state`` row the node receives (in :meth:`HalfcarNode.subscribe`; a
    polled subscription, the power monitor's, sets it once per poll, to the newest state taken)
    instead of by rclpy's ``TimeSource`` subscription to ``/clock``, whose subscription is removed
    here.  The time is the one the plant's ``/clock`` carries at step k, on every step (the plant
    publishes ``/clock`` only every ``clock_publish_every`` steps).  A ``/clock`` delivered every
    step cost, measured in one process, 3 x ~57 us of a 635 us step (deserialised into a message
    object, the ``TimeSource`` callback, the dispatch), against ~5 us to set the override.  Only a
    node that receives ``/halfcar/state`` may use this (controller, power_monitor); if rclpy's
    internals differ (no ``_time_source._clock_sub``), the ``/clock`` subscription stays.
    """
    source = getattr(node, "_time_source", None)
    sub = getattr(source, "_clock_sub", None)
    if sub is None:
        return None
    node.destroy_subscription(sub)
    source._clock_sub = None  # type: ignore[union-attr]
    return node.get_clock()


# ---------------------------------------------------------------------------------------------
# Run loops
# ---------------------------------------------------------------------------------------------
def _set_timer_slack(ns: int = 1) -> None:
    """Make sleeps wake up on time (Linux default timer slack is 50 us)."""
    with contextlib.suppress(Exception):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(29, ns, 0, 0, 0)  # PR_SET_TIMERSLACK


#: Deadline-miss episodes a :class:`LoopStats` keeps with their times (later ones are counted only).
MISS_EPISODES_KEPT = 1000


class LoopStats:
    """Timing of a :class:`RateLoop`: per-tick start and lateness [s], in preallocated arrays.

    ``capacity`` ticks are kept (no memory growth during a run); later ticks are counted only.
    """

    def __init__(self, capacity: int = 1_000_000) -> None:
        # np.full, not np.zeros: zeros come from calloc, whose pages the kernel maps only when first
        # written, so RSS would grow tick by tick (16 B per tick: ~10 MB in a 10-minute soak)
        self.starts = np.full(max(capacity, 2), 0.0)
        self.lateness = np.full(max(capacity, 2), 0.0)
        self.n = 0
        self.ticks = 0
        self.deadline_misses = 0
        #: runs of consecutive missed ticks: [first tick, misses, due of the first, end of the last
        #: (CLOCK_MONOTONIC s, ``time.perf_counter``), max lateness [s]], the first MISS_EPISODES_KEPT
        self.miss_episodes: list[list[float]] = []
        self.miss_episode_count = 0
        self._last_miss = -2
        #: garbage collections during the loop, by generation, and their pauses [s]
        self.gc_collections = [0, 0, 0]
        self.gc_pause_max = 0.0
        self.gc_pause_total = 0.0
        self._gc_started = 0.0

    def on_gc(self, phase: str, info: dict[str, int]) -> None:
        """``gc.callbacks`` hook: count collections and time their pauses."""
        if phase == "start":
            self._gc_started = time.perf_counter()
            return
        pause = time.perf_counter() - self._gc_started
        self.gc_collections[min(int(info.get("generation", 0)), 2)] += 1
        self.gc_pause_total += pause
        self.gc_pause_max = max(self.gc_pause_max, pause)

    def add(self, start: float, late: float) -> None:
        self.ticks += 1
        if self.n < self.starts.size:
            self.starts[self.n] = start
            self.lateness[self.n] = late
            self.n += 1

    def add_miss(self, tick: int, due: float, end: float, late: float) -> None:
        """Counted tick ``tick`` (0: the first; due at ``due``, late by ``late``) ended at ``end``,
        after its deadline."""
        self.deadline_misses += 1
        if tick == self._last_miss + 1 and self.miss_episode_count:
            if self.miss_episode_count > len(self.miss_episodes):  # an episode beyond the kept ones
                self._last_miss = tick
                return
            episode = self.miss_episodes[-1]
            episode[1] += 1
            episode[3] = end
            episode[4] = max(episode[4], late)
        else:
            self.miss_episode_count += 1
            if len(self.miss_episodes) < MISS_EPISODES_KEPT:
                self.miss_episodes.append([float(tick), 1.0, due, end, late])
        self._last_miss = tick

    def first_due(self) -> float | None:
        """When the first counted tick was due (CLOCK_MONOTONIC s); None before it."""
        return float(self.starts[0] - self.lateness[0]) if self.n else None

    def miss_windows(self) -> list[dict[str, float]]:
        """The kept miss episodes: ``tick`` counted from the first counted tick (the plant's step),
        ``at_s`` from that tick's due time, ``perf_from``/``perf_to`` on CLOCK_MONOTONIC
        (``time.perf_counter``: the clock a machine-stall probe stamps its gaps with)."""
        origin = self.first_due() or 0.0
        return [
            {
                "tick": int(tick),
                "misses": int(misses),
                "at_s": round(due - origin, 6),
                "duration_ms": round((end - due) * 1e3, 4),
                "late_max_ms": round(late * 1e3, 4),
                "perf_from": due,
                "perf_to": end,
            }
            for tick, misses, due, end, late in self.miss_episodes
        ]

    def report(self, period: float) -> dict[str, Any]:
        if self.n < 2:
            return {"ticks": float(self.ticks)}
        starts = self.starts[: self.n]
        err = np.abs(np.diff(starts) - period)
        late = self.lateness[: self.n]
        return {
            "ticks": float(self.ticks),
            "period_error_p50_ms": float(np.percentile(err, 50) * 1e3),
            "period_error_p99_ms": float(np.percentile(err, 99) * 1e3),
            "period_error_max_ms": float(err.max() * 1e3),
            "lateness_p99_ms": float(np.percentile(late, 99) * 1e3),
            "lateness_max_ms": float(late.max() * 1e3),
            "deadline_misses": float(self.deadline_misses),
            "deadline_miss_fraction": float(self.deadline_misses / self.ticks),
            "deadline_miss_episodes": self.miss_episode_count,
            "deadline_miss_windows": self.miss_windows(),
            # the loop's counted time on CLOCK_MONOTONIC: first due to the last start plus a period
            "loop_perf_from": self.first_due(),
            "loop_perf_to": float(starts[-1]) + period,
            "gc_collections_by_generation": list(self.gc_collections),
            "gc_pause_max_ms": self.gc_pause_max * 1e3,
            "gc_pause_total_ms": self.gc_pause_total * 1e3,
        }


class RateLoop:
    """A precise wall-clock loop at ``rate_hz`` that services an executor while it waits.

    rclpy timers at 1 kHz jitter by several hundred microseconds (the executor's wait, Python
    callback dispatch, 50 us timer slack).  This loop instead keeps an absolute schedule
    ``t0 + i h`` on ``time.perf_counter``: until ``busy_s`` before each tick it handles incoming
    messages with ``executor.spin_once(timeout)``; the last ``busy_s`` it busy-waits; then it calls
    ``tick()``.  Timer slack is set to 1 ns and the garbage collector is frozen at start.

    Tick i is *late* by ``start_i - (t0 + i h)``; its deadline is the start of the next period, so a
    tick whose work ends after ``t0 + (i + 1) h`` is a deadline miss.  A late loop does not skip
    ticks (simulated time must keep pace with wall time): it runs them back to back, each a miss.

    Where the misses come from (measured, 1 kHz graph, 2 shared cores): not the garbage collector
    -- after ``gc.freeze()`` the loop's allocations balance and no collection ran in 10 s (the
    summary reports ``gc_collections_by_generation`` and ``gc_pause_max_ms``), so the collector is
    left enabled -- but scheduling latency: the plant sleeps until ``busy_s`` before each tick, and
    when both cores are taken (the graph itself uses ~1.2-1.5 cores at 1 kHz: plant ~0.6 with the
    busy-wait, controller ~0.27, road_profile ~0.18, power_monitor ~0.16, recorder ~0.3) it wakes
    late.  Hence the plant's default ``sched_fifo_priority`` -1 (auto): SCHED_FIFO
    :data:`AUTO_FIFO_PRIORITY` in realtime where permitted (else one log line and normal
    scheduling).  Measured over 10 s runs at load 1-2: normal scheduling 0.8-3 % misses, p99 period
    error 0.4-0.7 ms; auto SCHED_FIFO 0.05-0.66 % misses, p99 < 0.05 ms.  At load 10 (other users'
    runs) a normal-priority controller starves and the plant stays in passive fallback (8000-9700
    of 10000 steps); the controller's auto priority is therefore one below the plant's
    (:data:`AUTO_FIFO_BY_NODE`; fallback 220-570 steps at the same load).  Neither starves the
    rest: the plant sleeps ~0.4 ms of every 1 ms, the controller ~0.75 ms.
    """

    def __init__(self, rate_hz: float, busy_s: float = 0.0003, capacity: int = 1_000_000) -> None:
        self.period = 1.0 / rate_hz
        self.busy_s = min(busy_s, self.period / 2)
        self.stats = LoopStats(capacity)

    def run(self, executor: Any, tick: Callable[[], bool], should_stop: Callable[[], bool]) -> None:
        _set_timer_slack()
        gc.collect()
        gc.freeze()
        gc.callbacks.append(self.stats.on_gc)
        try:
            self._run(executor, tick, should_stop)
        finally:
            with contextlib.suppress(ValueError):
                gc.callbacks.remove(self.stats.on_gc)

    def _run(self, executor: Any, tick: Callable[[], bool], should_stop: Callable[[], bool]) -> None:
        period = self.period
        t0 = time.perf_counter() + period
        i = 0
        perf = time.perf_counter
        while not should_stop():
            due = t0 + i * period
            while True:
                remaining = due - perf() - self.busy_s
                if remaining <= 0.0:
                    break
                executor.spin_once(timeout_sec=remaining)
                if should_stop():
                    return
            while perf() < due:
                pass
            start = perf()
            counted = tick()
            end = perf()
            if counted:
                self.stats.add(start, start - due)
                if end > due + period:
                    self.stats.add_miss(self.stats.ticks - 1, due, end, start - due)
            elif end > due + period:
                # an uncounted tick (before the start, or the start itself) has no simulated time to
                # keep pace with: the schedule moves on to the next period after it, keeping its phase
                t0 += math.ceil((end - due - period) / period) * period
            i += 1


def spin_events(executor: Any, should_stop: Callable[[], bool], timeout_s: float = 0.05) -> None:
    """Handle events until ``should_stop()``; ``spin_once`` in our own loop (EventsExecutor)."""
    while not should_stop():
        executor.spin_once(timeout_sec=timeout_s)


def spin_until(executor: Any, condition: Callable[[], bool], timeout_s: float) -> bool:
    """Handle events (``spin_once``, 10 ms at most each) until ``condition()`` or ``timeout_s`` [s] have passed.

    Returns ``condition()``'s last value: for waits in tests and tools ("the reader matched",
    "the player finished") that must neither hang nor sleep longer than needed.
    """
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        executor.spin_once(timeout_sec=0.01)
    return bool(condition())


def make_executor(context: Any) -> Any:
    """The executor of every node here: rclpy's EventsExecutor (3-6x faster than SingleThreaded)."""
    from rclpy.experimental import EventsExecutor

    return EventsExecutor(context=context)


# ---------------------------------------------------------------------------------------------
# main()
# ---------------------------------------------------------------------------------------------
def one_line(text: object) -> str:
    """``text`` with every run of whitespace (newlines too) as one space."""
    return " ".join(str(text).split())


def usage(node_name: str, doc: str) -> str:
    first = (doc or "").strip().splitlines()[0] if doc else node_name
    return (
        f"usage: ros2 run halfcar_ros {node_name} [--ros-args --params-file FILE] [-p name:=value ...]\n"
        f"  {first}\n"
        f"  Parameters: every name of README 'Parameters' (dotted, e.g. sim.mode); see config/halfcar.yaml."
    )


def help_requested(args: Sequence[str]) -> bool:
    """``-h``/``--help`` among the executable's own arguments (before ``--ros-args``)."""
    own = args[1 : list(args).index("--ros-args")] if "--ros-args" in args else args[1:]
    return "-h" in own or "--help" in own


def init_rclpy(args: Sequence[str]) -> tuple[Any, dict[str, bool]]:
    """``rclpy.init`` on a new Context without rclpy's signal handlers; SIGINT/SIGTERM set ``stop["flag"]``.

    The process's DDS profile is set first (:func:`halfcar_ros.nodes.middleware.use_halfcar_dds_profile`).
    """
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    use_halfcar_dds_profile()
    stop = {"flag": False}

    def on_signal(_signum: int, _frame: object) -> None:
        stop["flag"] = True

    context = rclpy.Context()
    rclpy.init(args=list(args), context=context, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    return context, stop


def build_node(prog: str, factory: Callable[..., Any], ros_args: RosArgs, context: Any) -> Any:
    """The node from ``factory`` with the last params file as its source, or None after a one-line error."""
    from rclpy.exceptions import ParameterException

    try:
        source = ros_args.params_files[-1] if ros_args.params_files else None
        base_dir = Path(source).resolve().parent if source else None
        return factory(context=context, params_source=source, base_dir=base_dir)
    except (ParamError, ParameterException) as exc:
        print(f"{prog}: error: {one_line(str(exc))}", file=sys.stderr, flush=True)
        return None


#: How long a node's teardown (executor, node, rclpy shutdown) may take once its summary is out [s].
TEARDOWN_TIMEOUT_S = 5.0
#: If the watchdog's Python thread cannot run (a C call that hangs holding the GIL), faulthandler
#: ends the process this much later instead [s].
TEARDOWN_BACKSTOP_S = 5.0
#: The start of the one line the watchdog prints (run_graph looks for it in a node's log).
TEARDOWN_HUNG_TEXT = "teardown did not finish within"
#: The first line faulthandler prints when the backstop fires (``Timeout (0:00:10)!``).
FAULTHANDLER_TIMEOUT_LINE = re.compile(r"^Timeout \(\d+:\d\d:\d\d(\.\d+)?\)!$", re.MULTILINE)


def drop_realtime_priority() -> int:
    """Put every thread of this process (the DDS threads too) back to normal scheduling.

    SCHED_FIFO is set before ``rclpy.init`` so that the middleware's threads inherit it; once the
    loop is over, the acknowledgement wait and the teardown run under normal scheduling, where
    no thread of the process can starve another on its core (a realtime plant's teardown was the
    one that hung in CI).  Returns how many threads were changed.
    """
    changed = 0
    try:
        tids = [int(tid) for tid in os.listdir("/proc/self/task")]
    except OSError:
        tids = [0]
    for tid in tids:
        with contextlib.suppress(OSError):
            if os.sched_getscheduler(tid) != os.SCHED_OTHER:
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
                changed += 1
    return changed


class TeardownWatchdog:
    """Ends the process if its teardown hangs, once everything the node owes is out.

    For the teardown after a run, when the summary, the acknowledged messages and the closed bag
    are already out: Fast DDS's participant teardown was seen to hang for minutes (twice in full
    test runs, once after the recorder had been SIGKILLed).

    * after ``timeout_s``, a daemon thread prints one line (``<what>: teardown did not finish
      within ...``) on stderr and exits with ``code()``, the run's exit code;
    * a hang inside a C call that holds the GIL stops that thread too: ``faulthandler``'s own
      thread (which needs no GIL) then, ``backstop_s`` later, prints every thread's stack on stderr
      and exits with code 1.  ``run_graph`` recognises both in the node's log and reports the
      run as complete with a warning when the node's summary says it succeeded.

    :meth:`cancel` when the teardown has finished.
    """

    def __init__(
        self, timeout_s: float, code: Callable[[], int], what: str, backstop_s: float = TEARDOWN_BACKSTOP_S
    ) -> None:
        self.timeout_s = timeout_s
        self.code = code
        self.what = what
        self.timer = threading.Timer(timeout_s, self._expire)
        self.timer.daemon = True
        self.timer.start()
        faulthandler.dump_traceback_later(timeout_s + backstop_s, exit=True, file=sys.stderr)

    def _expire(self) -> None:
        code = self.code()
        print(f"{self.what}: {TEARDOWN_HUNG_TEXT} {self.timeout_s:g} s; exiting (code {code})", file=sys.stderr)
        with contextlib.suppress(Exception):
            sys.stdout.flush()
            sys.stderr.flush()
        os._exit(code)

    def cancel(self) -> None:
        self.timer.cancel()
        faulthandler.cancel_dump_traceback_later()


def shutdown_quietly(executor: Any, node: Any, context: Any, code: Callable[[], int], what: str) -> None:
    """Shut the executor down, destroy the node, shut rclpy down: each step even if the one before failed.

    Under a :class:`TeardownWatchdog` (exit code ``code()``, name ``what`` in its line).
    """
    import rclpy

    watchdog = TeardownWatchdog(TEARDOWN_TIMEOUT_S, code, what)
    try:
        with contextlib.suppress(Exception):
            if executor is not None:
                executor.shutdown()
        with contextlib.suppress(Exception):
            if node is not None:
                node.destroy_node()
        with contextlib.suppress(Exception):
            rclpy.shutdown(context=context)
    finally:
        watchdog.cancel()


def run_node(node_name: str, factory: Callable[..., Any], argv: Sequence[str] | None = None, doc: str = "") -> int:
    """``main()`` of a node: validate parameters, spin, stop cleanly; return the exit code."""
    args = list(sys.argv if argv is None else argv)
    prog = node_name
    if help_requested(args):
        print(usage(node_name, doc))
        return EXIT_OK
    try:
        ros_args = parse_ros_args(args)
        params, local = prevalidate(node_name, ros_args)
    except ParamError as exc:
        print(f"{prog}: error: {one_line(str(exc))}", file=sys.stderr, flush=True)
        return EXIT_BAD_INPUT

    sched_note = ""
    fifo_spec = {spec.name: spec for spec in NODE_LOCAL.get(node_name, ())}.get("sched_fifo_priority")
    priority = int(local.get("sched_fifo_priority", fifo_spec.default if fifo_spec else 0) or 0)  # type: ignore[call-overload]
    if priority < 0:  # auto (plant, controller): SCHED_FIFO in realtime, where permitted (see RateLoop)
        priority = AUTO_FIFO_BY_NODE.get(node_name, 0) if params.sim.mode == "realtime" else 0
    if priority:
        # before rclpy.init, so that the DDS threads created there inherit the policy
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            sched_note = f"SCHED_FIFO priority {priority}"
        except (OSError, AttributeError) as exc:
            sched_note = f"SCHED_FIFO {priority} not permitted ({exc}); normal scheduling"
    try:
        context, stop = init_rclpy(args)
    except Exception as exc:  # RCLError: rcl's own parse of --ros-args, or of ROS_* variables
        if priority:
            drop_realtime_priority()
        reason = one_line(str(exc)).split(", at ")[0]
        print(
            f"{prog}: error: rclpy.init failed ({reason}); check the --ros-args ([--params-file FILE] "
            "[-p name:=value] ...) and the ROS_* environment variables (ROS_DOMAIN_ID: an integer)",
            file=sys.stderr,
            flush=True,
        )
        return EXIT_BAD_INPUT
    node = None
    executor = None
    code = EXIT_OK
    try:
        node = build_node(prog, factory, ros_args, context)
        if node is None:
            return EXIT_BAD_INPUT
        executor = make_executor(context)
        executor.add_node(node)
        if sched_note:
            node.extra["scheduling"] = sched_note
        node.log("info", node.startup_text() + (f"; {sched_note}" if sched_note else ""))
        dds_warning = profile_limit_warning(use_halfcar_dds_profile(), max(LOCKSTEP_DEPTH, REALTIME_DEPTH))
        if dds_warning:
            node.log("warning", dds_warning)
        if params.sim.mode == "realtime" and node.tick_rate_hz() is not None:
            rate = node.tick_rate_hz()
            capacity = int(params.sim.duration * rate) + 10
            loop = RateLoop(rate, busy_s=node.BUSY_WAIT_S, capacity=capacity)
            node.rate_loop = loop
            loop.run(executor, node.tick, lambda: stop["flag"] or node.done)
            node.counters.deadline_misses = loop.stats.deadline_misses
        else:
            spin_events(executor, lambda: stop["flag"] or node.done)
        if stop["flag"] and not node.done:
            node.extra["stopped_by_signal"] = True
            node.finish()
        if priority:
            drop_realtime_priority()  # the run is over: the end and the teardown need no SCHED_FIFO
        acked = time.monotonic()
        node.flush()
        node.extra["ack_wait_s"] = round(time.monotonic() - acked, 3)
        code = node.exit_code
        node.log("info", node.summary_text())
        write_summary(node.summary())
    except KeyboardInterrupt:  # a second Ctrl-C during shutdown
        code = EXIT_OK
    finally:
        failing = sys.exc_info()[0] is not None  # an exception on its way out: Python would exit 1
        shutdown_quietly(executor, node, context, lambda: EXIT_FAILED if failing else code, prog)
    return code


def write_summary(summary: Mapping[str, Any]) -> None:
    """Write ``<HALFCAR_SUMMARY_DIR>/<node>.summary.json`` if that environment variable is set."""
    folder = os.environ.get(SUMMARY_DIR_ENV)
    if not folder:
        return
    path = Path(folder) / f"{summary['node']}.summary.json"
    with contextlib.suppress(OSError):
        path.write_text(json.dumps(summary, indent=1, default=_json_default) + "\n", encoding="utf-8")


def _json_default(value: object) -> object:
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return str(value)


def flat_overrides(values: Mapping[str, ParamValue]) -> list[Any]:
    """rclpy ``Parameter`` objects for ``parameter_overrides`` (in-process tests)."""
    from rclpy.parameter import Parameter

    return [Parameter(name, value=value) for name, value in values.items()]
