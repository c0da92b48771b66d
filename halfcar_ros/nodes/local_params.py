"""The executables' own parameters: what each node declares besides the physics of ``core.params.SCHEMA``.

One table for every executable (:data:`NODE_LOCAL`), with no rclpy import, so that ``run_graph``
validates a node's command line before it starts the node, and the node declares exactly these.
"""

from __future__ import annotations

from halfcar_ros.core.params import LIVE_PARAMETERS, SCHEMA, ParamSpec, ParamValue
from halfcar_ros.nodes.reader_order import READER_ORDER_TIMEOUT_S

#: SCHED_FIFO priorities in realtime mode where permitted (``sched_fifo_priority`` -1, "auto"): the
#: rig's processes run above all normal work, so that other load on the machine can neither make
#: the plant late nor starve the road, the power monitor or the recorder (whose histories then
#: only have to ride out the host's own stalls); the plant's tick preempts the controller, and
#: both preempt the observers.
AUTO_FIFO_BY_NODE: dict[str, int] = {
    "plant_simulator": 50,
    "controller": 49,
    "road_profile": 45,
    "power_monitor": 44,
    "recorder": 43,
}


#: realtime: which of two CPUs a node's process is pinned to where it may use at least two
#: (``cpu_affinity`` auto, which is not the default): 0, the last CPU it may use, for the plant's loop
#: and the road (whose rows the plant takes); 1, the one before it, for the controller and the
#: observers.  Pinned, a process keeps its caches and its wake-ups stay on one CPU: 5-28 % less CPU
#: for the same run; but a pinned node cannot move away from a busier thread of higher priority on
#: its CPU (doc/timing-modes.md, scheduling).  A process of several nodes goes where its first node
#: in this order goes.
AUTO_CPU_BY_NODE: dict[str, int] = {
    "plant_simulator": 0,
    "road_profile": 0,
    "controller": 1,
    "power_monitor": 1,
    "recorder": 1,
}
#: The values of ``cpu_affinity``.
AFFINITY_CHOICES = ("auto", "none")


def affinity_spec(node: str) -> ParamSpec:
    """The ``cpu_affinity`` parameter of ``node`` (auto: :data:`AUTO_CPU_BY_NODE`)."""
    place = "the last CPU the process may use" if AUTO_CPU_BY_NODE.get(node) == 0 else "the CPU before the last"
    return ParamSpec(
        "cpu_affinity",
        "none",
        "",
        "none: the CPUs the process was started with (e.g. by taskset); auto: in realtime mode, where the "
        f"process may use two CPUs or more, pin it to {place} (the plant and the road on one, the controller "
        "and the observers on the other)",
        choices=AFFINITY_CHOICES,
    )


def fifo_spec(node: str) -> ParamSpec:
    """The ``sched_fifo_priority`` parameter of ``node`` (auto: :data:`AUTO_FIFO_BY_NODE`)."""
    return ParamSpec(
        "sched_fifo_priority",
        -1,
        "",
        "run the process under SCHED_FIFO at this priority (1..99; 0: normal scheduling; -1: auto, "
        f"{AUTO_FIFO_BY_NODE.get(node, 0)} in realtime mode and normal scheduling in lockstep); needs CAP_SYS_NICE, "
        "else one log line and normal scheduling",
        low=-1,
        high=99,
    )


def rig_specs(node: str) -> tuple[ParamSpec, ...]:
    """The scheduling parameters of a graph node: ``sched_fifo_priority`` and ``cpu_affinity``."""
    return (fifo_spec(node), affinity_spec(node))


CONTROLLER_PARAMS: tuple[ParamSpec, ...] = rig_specs("controller")

#: The nodes whose SCHEMA parameters of :data:`~halfcar_ros.core.params.LIVE_PARAMETERS` are settable
#: during a realtime run (``ros2 param set``); on every other node every parameter is read-only.
LIVE_BY_NODE: dict[str, tuple[str, ...]] = {"controller": LIVE_PARAMETERS}

#: The /halfcar/state subscribers of the graph's own, which the plant waits for before step 0
#: (controller, power_monitor); run_graph adds the recorder.
GRAPH_STATE_SUBSCRIBERS = 2

PLANT_PARAMS: tuple[ParamSpec, ...] = (
    *rig_specs("plant_simulator"),
    ParamSpec(
        "wait_for_subscribers",
        -1,
        "",
        "number of /halfcar/state subscribers to wait for before step 0 (-1: the graph's own, i.e. "
        "controller and power_monitor; run_graph adds the recorder)",
        low=-1,
        high=1000,
    ),
    ParamSpec(
        "clock_publish_every",
        25,
        "",
        "publish /clock at every this many steps (and at the final step); 1: every step",
        low=1,
        high=1_000_000,
    ),
)

RECORDER_PARAMS: tuple[ParamSpec, ...] = (
    *rig_specs("recorder"),
    ParamSpec("output", "", "", "bag directory to create (must not exist); empty: rosbag2_<date>-<time> here"),
    ParamSpec("topics", "", "", "comma-separated topics to record; empty: every /halfcar/* topic and /clock"),
    ParamSpec("flush_interval", 1.0, "s", "write the open chunk to disk at least this often", low=0.0,
              high=60.0, low_open=True),
    ParamSpec("compression", "none", "", "MCAP chunk compression", choices=("none", "zstd", "lz4")),
    ParamSpec("discovery_period", 0.5, "s", "how often the graph is polled for new topics", low=0.01, high=60.0),
    ParamSpec("take_period", 0.01, "s", "how often the received messages are taken and written (in order of "
              "reception)", low=0.0005, high=1.0),
    ParamSpec("state_last", True, "", "subscribe /halfcar/state only once every other graph topic has a publisher "
              "(the plant starts when it sees the recorder's state subscription, so no topic is missed)"),
    ParamSpec("match_timeout", 10.0, "s", "state_last: subscribe /halfcar/state anyway after this long (warning "
              "naming the topics without a publisher)", low=0.0, high=600.0),
    ParamSpec("reader_order", True, "", "subscribe /halfcar/state, /halfcar/command and /halfcar/road only after "
              "the graph's own readers of them (controller and power_monitor; plant_simulator) are discovered, "
              f"{READER_ORDER_TIMEOUT_S:g} s at most: a writer delivers to its readers in the order it matched them"),
)  # fmt: skip

#: bag_player: KEEP_LAST depth of a topic whose recorded history is unusable (unknown, system default, depth 0).
PLAYER_FALLBACK_DEPTH = 1000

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
              f"{PLAYER_FALLBACK_DEPTH} where the recording has no usable depth)", low=0, high=1000000),
)  # fmt: skip

#: Every executable's own parameters, by node name.
NODE_LOCAL: dict[str, tuple[ParamSpec, ...]] = {
    "controller": CONTROLLER_PARAMS,
    "plant_simulator": PLANT_PARAMS,
    "road_profile": rig_specs("road_profile"),
    "power_monitor": rig_specs("power_monitor"),
    "recorder": RECORDER_PARAMS,
    "bag_player": PLAYER_PARAMS,
}


def local_specs(node: str) -> dict[str, ParamSpec]:
    """``{name: spec}`` of ``node``'s own parameters."""
    return {spec.name: spec for spec in NODE_LOCAL.get(node, ())}


def node_specs(node: str) -> tuple[ParamSpec, ...]:
    """Every parameter the node declares: the whole SCHEMA plus its own ones."""
    return SCHEMA + NODE_LOCAL.get(node, ())


def check_local(spec: ParamSpec, value: object, source: str) -> ParamValue:
    """Check a node-local value; an empty string is allowed for a string parameter (means "unset")."""
    if spec.kind is str and value == "":
        return ""
    return spec.check(value, source)


def _default_text(spec: ParamSpec) -> str:
    value = spec.default
    if isinstance(value, str):
        return f"`'{value}'`"
    if isinstance(value, bool):
        return str(value).lower()
    return f"{value:g}" if isinstance(value, float) else str(value)


def node_local_markdown() -> str:
    """The node-local table of doc/parameters.md: node, parameter, unit, default, allowed values, meaning."""
    rows = ["| node | parameter | unit | default | allowed | meaning |", "|---|---|---|---|---|---|"]
    for node, specs in NODE_LOCAL.items():
        for spec in specs:
            allowed = spec.allowed().replace(f" [{spec.unit}]", "") if spec.unit else spec.allowed()
            if spec.kind is str and spec.choices is None:
                allowed = "a string (empty: unset)"
            rows.append(
                f"| `{node}` | `{spec.name}` | {spec.unit} | {_default_text(spec)} | {allowed} | {spec.description} |"
            )
    return "\n".join(rows)
