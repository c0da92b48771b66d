"""The topics of the half-car graph: names, field layouts, and CDR encoding without rclpy.

Every data topic is ``std_msgs/msg/Float64MultiArray``.  ``layout.dim[0]`` names the fields:
``label`` is the comma-separated field names, ``size`` their number, ``stride`` = ``size``, and
``data_offset`` is 0.  Field 0 is always ``t`` (simulation time, s) and field 1 ``k`` (step index).
A bag is therefore readable without this code.

This module is the one definition of those layouts.  It also encodes and decodes the CDR bytes
of such messages directly (little-endian XCDR1, the encoding rosbag2 records), so the offline
simulation can write bags and the analysis can read them fast, with no ROS installation at all:
for a given layout the data always starts at the same byte offset, so a whole topic decodes as
one numpy array.

Timing convention (see also ``halfcar_ros.core.plant``): a ``/halfcar/state`` message of step k
holds the state at t_k = k h; its ``u_f, u_r``, accelerations and tyre forces are evaluated at
t_k with the command that was held over the preceding step [t_(k-1), t_k] (zero for k = 0).  The
``/halfcar/command`` of step k is computed from state k and held over [t_k, t_(k+1)].  The
``/halfcar/road`` message of step k describes the road over [t_k, t_(k+1)]: its values and
rates at both ends (the plant interpolates them with a cubic Hermite polynomial inside the step).
"""

from __future__ import annotations

import functools
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

FLOAT64_MULTI_ARRAY = "std_msgs/msg/Float64MultiArray"
CLOCK_TYPE = "rosgraph_msgs/msg/Clock"

#: ros2msg definitions, as rosbag2 stores them in the MCAP schema records.
FLOAT64_MULTI_ARRAY_MSGDEF = (
    "# Please look at the MultiArrayLayout message definition for\n"
    "# documentation on all multiarrays.\n"
    "\n"
    "MultiArrayLayout  layout        # specification of data layout\n"
    "float64[]         data          # array of data\n"
    "\n"
    "================================================================================\n"
    "MSG: std_msgs/MultiArrayLayout\n"
    "MultiArrayDimension[] dim # Array of dimension properties\n"
    "uint32 data_offset        # padding elements at front of data\n"
    "\n"
    "================================================================================\n"
    "MSG: std_msgs/MultiArrayDimension\n"
    "string label   # label of given dimension\n"
    "uint32 size    # size of given dimension (in type units)\n"
    "uint32 stride  # stride of given dimension\n"
)
CLOCK_MSGDEF = (
    "# This message communicates the current time.\n"
    "builtin_interfaces/Time clock\n"
    "\n"
    "================================================================================\n"
    "MSG: builtin_interfaces/Time\n"
    "int32 sec\n"
    "uint32 nanosec\n"
)

_CDR_HEADER = b"\x00\x01\x00\x00"  # CDR, little endian


@dataclass(frozen=True)
class TopicLayout:
    """A ``Float64MultiArray`` topic: its name and its field names (the layout label)."""

    name: str
    fields: tuple[str, ...]
    description: str

    def __post_init__(self) -> None:
        if self.fields[:2] != ("t", "k"):
            raise ValueError(f"{self.name}: fields must start with t, k")
        if len(set(self.fields)) != len(self.fields):
            raise ValueError(f"{self.name}: duplicate field names")

    @property
    def label(self) -> str:
        return ",".join(self.fields)

    @property
    def size(self) -> int:
        return len(self.fields)

    def index(self, field: str) -> int:
        return self.fields.index(field)

    @property
    def cdr_prefix(self) -> bytes:
        """The CDR bytes that precede the float64 data (header, layout, data length), zero padded."""
        return _cdr_prefix(self.label, self.size)[0]

    @property
    def cdr_prefix_mask(self) -> npt.NDArray[np.bool_]:
        """True at the prefix bytes that carry information (False at alignment padding).

        Serializers need not zero the padding (rclpy's does not), so comparisons skip it.
        """
        return _cdr_prefix(self.label, self.size)[1]

    def encode(self, values: Sequence[float] | FloatArray) -> bytes:
        """CDR bytes of one message with these values (in field order)."""
        data = np.ascontiguousarray(values, dtype="<f8")
        if data.shape != (self.size,):
            raise ValueError(f"{self.name}: expected {self.size} values, got shape {data.shape}")
        return self.cdr_prefix + data.tobytes()

    def encode_many(self, rows: FloatArray) -> list[bytes]:
        """CDR bytes of each row of a (n, size) array."""
        rows = np.ascontiguousarray(rows, dtype="<f8")
        if rows.ndim != 2 or rows.shape[1] != self.size:
            raise ValueError(f"{self.name}: expected shape (n, {self.size}), got {rows.shape}")
        prefix = self.cdr_prefix
        width = 8 * self.size
        blob = rows.tobytes()
        return [prefix + blob[i * width : (i + 1) * width] for i in range(rows.shape[0])]

    def as_dict(self, values: Sequence[float] | FloatArray) -> dict[str, float]:
        return {name: float(v) for name, v in zip(self.fields, values, strict=False)}

    def row(self, mapping: Mapping[str, float]) -> FloatArray:
        """Values in field order from a ``{field: value}`` mapping (every field required)."""
        missing = [f for f in self.fields if f not in mapping]
        if missing:
            raise KeyError(f"{self.name}: missing fields {missing}")
        return np.array([mapping[f] for f in self.fields], dtype=np.float64)


@functools.lru_cache(maxsize=256)
def _cdr_prefix(label: str, size: int) -> tuple[bytes, npt.NDArray[np.bool_]]:
    raw = label.encode("utf-8") + b"\x00"
    body = bytearray()
    mask: list[bool] = [False, True, False, False]  # encapsulation options bytes are not compared

    def put(chunk: bytes) -> None:
        body.extend(chunk)
        mask.extend([True] * len(chunk))

    def pad(n: int) -> None:
        while len(body) % n:
            body.append(0)
            mask.append(False)

    put(struct.pack("<I", 1))  # dim sequence length
    put(struct.pack("<I", len(raw)) + raw)
    pad(4)
    put(struct.pack("<II", size, size))  # size, stride
    put(struct.pack("<I", 0))  # data_offset
    put(struct.pack("<I", size))  # data sequence length
    pad(8)
    return _CDR_HEADER + bytes(body), np.array(mask, dtype=bool)


def decode_float64_multi_array(blob: bytes) -> tuple[str, FloatArray]:
    """Decode any ``Float64MultiArray`` CDR message (little endian): (label of dim[0], data).

    General decoder for one message (any number of dims); the fast path for a whole topic is
    :func:`decode_rows`.  Raises ``ValueError`` on malformed bytes.
    """
    if len(blob) < 8 or blob[1] != 0x01:
        raise ValueError("not a little-endian CDR message")
    body = memoryview(blob)[4:]
    pos = 0

    def align(n: int) -> None:
        nonlocal pos
        pos += (-pos) % n

    def u32() -> int:
        nonlocal pos
        align(4)
        (value,) = struct.unpack_from("<I", body, pos)
        pos += 4
        return int(value)

    ndim = u32()
    label = ""
    for i in range(ndim):
        length = u32()
        text = bytes(body[pos : pos + length - 1]).decode("utf-8")
        pos += length
        u32()
        u32()
        if i == 0:
            label = text
    u32()  # data_offset
    count = u32()
    align(8)
    end = pos + 8 * count
    if end > len(body):
        raise ValueError("truncated Float64MultiArray")
    return label, np.frombuffer(body[pos:end], dtype="<f8").copy()


def decode_rows(layout: TopicLayout, blobs: Sequence[bytes]) -> FloatArray:
    """Decode many messages of one layout at once into a (n, size) float64 array.

    Every message must carry exactly this layout (checked by comparing its CDR prefix);
    otherwise falls back to decoding message by message and checks the label.
    """
    prefix = np.frombuffer(layout.cdr_prefix, dtype=np.uint8)
    mask = layout.cdr_prefix_mask
    width = prefix.size + 8 * layout.size
    n = len(blobs)
    if n == 0:
        return np.empty((0, layout.size), dtype=np.float64)
    joined = b"".join(blobs)
    if len(joined) == n * width:
        frame = np.frombuffer(joined, dtype=np.uint8).reshape(n, width)
        if (frame[:, : prefix.size][:, mask] == prefix[mask]).all():
            return frame[:, prefix.size :].copy().view("<f8").reshape(n, layout.size)
    rows = np.empty((n, layout.size), dtype=np.float64)
    for i, blob in enumerate(blobs):
        label, data = decode_float64_multi_array(blob)
        if label != layout.label or data.shape != (layout.size,):
            raise ValueError(
                f"{layout.name}: message {i} has layout '{label}' ({data.size} values), expected '{layout.label}'"
            )
        rows[i] = data
    return rows


def encode_clock(t: float) -> bytes:
    """CDR bytes of a ``rosgraph_msgs/msg/Clock`` at simulation time ``t`` [s]."""
    sec, nanosec = split_time(t)
    return _CDR_HEADER + struct.pack("<iI", sec, nanosec)


def decode_clock(blob: bytes) -> float:
    sec, nanosec = struct.unpack_from("<iI", blob, 4)
    return float(sec + nanosec * 1e-9)


def split_time(t: float) -> tuple[int, int]:
    """Seconds and nanoseconds of ``t`` (rounded to the nearest nanosecond)."""
    total = round(t * 1e9)
    return total // 1_000_000_000, total % 1_000_000_000


ROAD = TopicLayout(
    "/halfcar/road",
    (
        "t", "k",
        "z_rf", "z_rr", "z_rf_dot", "z_rr_dot",
        "z_rf_end", "z_rr_end", "z_rf_dot_end", "z_rr_dot_end",
    ),
    "road under the front and rear tyre at t_k [m, m/s], and at t_(k+1) (the end of step k)",
)  # fmt: skip

STATE = TopicLayout(
    "/halfcar/state",
    (
        "t", "k",
        "z_c", "z_c_dot", "phi", "phi_dot", "z_f", "z_f_dot", "z_r", "z_r_dot",
        "d_f", "d_r", "d_f_dot", "d_r_dot",
        "z_c_ddot", "phi_ddot", "F_tf", "F_tr", "u_f", "u_r",
        "z_rf", "z_rr", "z_rf_dot", "z_rr_dot",
        "command_age", "passive_fallback",
    ),
    "plant state at t_k [m, m/s, rad, rad/s], suspension travel and rate, accelerations, dynamic "
    "tyre forces [N], applied actuator forces [N], road at t_k, command age [s] and passive fallback flag",
)  # fmt: skip

COMMAND = TopicLayout(
    "/halfcar/command",
    ("t", "k", "u_f", "u_r"),
    "actuator forces for step k [N], positive pushes the body up and the wheel down",
)

CONTROLLER_STATE = TopicLayout(
    "/halfcar/controller_state",
    (
        "t", "k",
        "theta_1_hat", "theta_2_hat", "e_1", "e_2", "e_3", "e_4", "z_c_ref", "phi_ref",
        "M_hat", "I_hat", "z_c_ref_dot", "phi_ref_dot", "u_1", "u_2", "F_z", "F_phi",
        "P_1", "P_2", "W_1", "W_2", "saturated",
    ),
    "estimates (theta = 1/M, 1/I and M, I), tracking errors, references, channel inputs and the "
    "composite law's regression data",
)  # fmt: skip

POWER = TopicLayout(
    "/halfcar/power",
    (
        "t", "k",
        "p_act", "e_act", "e_consumed", "e_regen", "p_paper_f", "p_paper_r",
        "p_act_avg", "e_paper_f", "e_paper_r", "p_paper_avg_f", "p_paper_avg_r", "u_sq_integral",
    ),
    "actuator mechanical power [W] and energies [J] (MODEL.md section 7): net, consumed, "
    "regenerable; the seed paper's per-corner formula and its running average; int(u_f^2+u_r^2) dt [N^2 s]",
)  # fmt: skip

CLOCK_TOPIC = "/clock"

#: ``std_msgs/msg/String``, one message per graph node at its start, JSON
#: ``{"node": name, "role": kind, "params_yaml": params-file text}`` (``role``: ``plant_simulator``,
#: ``controller``, ...; ``node``: its name, remapped or not): the core parameters that node runs
#: with (its params file and every override it was given).  Reliable and transient local (depth 1 per
#: writer), so a recorder that matches late still gets each one.  Analysis takes the truth
#: (vehicle, road, sim) from the plant's and the ``controller.*`` values from the controller's;
#: without this topic, from the recorder's own parameters in ``custom_data``.
PARAMETERS_TOPIC = "/halfcar/parameters"
STRING_TYPE = "std_msgs/msg/String"
#: ``std_msgs/msg/String``, one JSON object per event ``{"node": name, "event": kind, ...}``: the
#: nodes' status events (:mod:`halfcar_ros.nodes.reports` names the kinds).
STATUS_TOPIC = "/halfcar/status"


@dataclass(frozen=True)
class GraphQos:
    """The QoS every graph topic is offered and requested with, ROS-free (rosbag2 version-9 policy names).

    The nodes build their ``rclpy`` profiles from it and the offline ``simulate`` records it as the
    offered QoS, so a played-back offline bag matches the graph's readers.
    """

    history: str
    depth: int
    reliability: str
    durability: str


#: QoS per timing mode.  Reliable and transient-local in both: lockstep must never drop, and a
#: reader that matches late (discovery on a loaded machine takes seconds) still receives the first
#: road rows and states.  The depth is the slack a slow reader has before it loses messages:
#: lockstep 10000, the road's preload (ROAD_PRELOAD_ROWS) plus the slack; realtime 30000 (30 s at
#: 1 kHz), so that an observer starved for seconds (the recorder beside other work, a stalled
#: host) still receives every message.  The realtime controller reads the states volatile, newest
#: only (``nodes.qos.latest_only_qos``), so a restarted one is not first sent that history.  A depth
#: above 5000 needs halfcar_ros's DDS profile (nodes/fastdds_profiles.xml).
GRAPH_QOS: dict[str, GraphQos] = {
    "lockstep": GraphQos("keep_last", 10000, "reliable", "transient_local"),
    "realtime": GraphQos("keep_last", 30000, "reliable", "transient_local"),
}

#: lockstep: the road rows road_profile publishes before the plant starts, and the plant waits to
#: hold before it publishes state 0 (all of them for a run of up to 8 s at 1 kHz; longer runs get
#: the rest in bursts, ``road_profile.BATCH`` rows every BATCH steps).  A burst costs the plant's
#: process a DDS delivery per row while it steps (doc/performance.md).  Must leave the readers'
#: slack: PRELOAD + LEAD + BATCH <= the lockstep depth.
ROAD_PRELOAD_ROWS = 8000
#: realtime: the road rows road_profile keeps published ahead of the plant's step (1 s at 1 kHz),
#: and the preload the plant waits for before state 0: a road source starved for less than this
#: never makes the plant hold the road.
REALTIME_ROAD_LEAD = 1000

#: Every Float64MultiArray topic of the graph, by name.
LAYOUTS: dict[str, TopicLayout] = {layout.name: layout for layout in (ROAD, STATE, COMMAND, CONTROLLER_STATE, POWER)}


def layout_for_label(topic: str, label: str) -> TopicLayout:
    """The known layout of ``topic``, or a layout built from a bag's own label (self-describing)."""
    known = LAYOUTS.get(topic)
    if known is not None and known.label == label:
        return known
    return TopicLayout(topic, tuple(label.split(",")), "from the bag's layout label")
