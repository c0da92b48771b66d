"""The node graph in one process (one Context, one loop: :mod:`~halfcar_ros.nodes.composed`), and a topic collector.

Used by the graph tests and the benchmark; no launch files.  :func:`run_inprocess` creates the
four nodes in a fresh ``Context`` whose arguments carry the params file and ``-p`` overrides
(exactly what ``--ros-args`` gives each process), runs them until every node is done, and
returns what a :class:`Collector` (an ordinary, deserialising subscriber: an independent reader
of the wire format) received on every topic.

The Context is created with ``ROS_AUTOMATIC_DISCOVERY_RANGE=OFF`` (nodes in one Context still talk)
and ``domain_id`` (pass one of your own).
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from halfcar_ros.nodes.codec import msg_to_row
from halfcar_ros.nodes.composed import Composed
from halfcar_ros.nodes.context import ros_context
from halfcar_ros.nodes.polling import ignore_message
from halfcar_ros.nodes.qos import qos_for
from halfcar_ros.nodes.ros_args import format_override
from halfcar_ros.nodes.runner import make_executor
from halfcar_ros.topics import LAYOUTS, FloatArray


class Collector:
    """Keeps every row of ``topics`` (deserialised ``Float64MultiArray``), in arrival order: :meth:`take`.

    Its readers are outside the executor and deserialise into message objects (an independent
    reader of the wire format, not the nodes' codec).
    """

    def __init__(self, context: Any, mode: str, topics: Sequence[str] | None = None, name: str = "collector") -> None:
        import rclpy
        from std_msgs.msg import Float64MultiArray

        self.node = rclpy.create_node(name, context=context)
        self.rows: dict[str, list[FloatArray]] = {}
        self.errors: list[str] = []
        self._subs: dict[str, Any] = {}
        qos = qos_for(mode)
        for topic in topics if topics is not None else list(LAYOUTS):
            self.rows[topic] = []
            self._subs[topic] = self.node.create_subscription(Float64MultiArray, topic, ignore_message, qos)

    def take(self) -> int:
        """Take every message received so far; the number taken."""
        taken = 0
        for topic, sub in self._subs.items():
            layout = LAYOUTS[topic]
            while True:
                with sub.handle:
                    got = sub.handle.take_message(sub.msg_type, False)
                if got is None:
                    break
                taken += 1
                try:
                    self.rows[topic].append(msg_to_row(layout, got[0]))
                except ValueError as exc:
                    self.errors.append(str(exc))
        return taken

    def drain(self, expected: Mapping[str, int], timeout_s: float = 10.0) -> None:
        """Take until every topic holds ``expected[topic]`` rows (what its publishers said they sent), or timeout."""
        limit = time.monotonic() + timeout_s
        while any(len(self.rows[t]) < n for t, n in expected.items() if t in self.rows) and time.monotonic() < limit:
            if not self.take():
                time.sleep(0.005)
        self.take()

    def array(self, topic: str) -> FloatArray:
        rows = self.rows[topic]
        return np.array(rows) if rows else np.empty((0, LAYOUTS[topic].size))


@dataclass
class InprocessResult:
    topics: dict[str, FloatArray]
    summaries: dict[str, dict[str, Any]]
    wall_time_s: float
    exit_codes: dict[str, int] = field(default_factory=dict)
    collector_errors: list[str] = field(default_factory=list)


def local_context(args: Sequence[str], domain_id: int | None) -> Any:
    """An initialised rclpy Context whose traffic never leaves this process (discovery OFF)."""
    return ros_context(domain_id, "OFF", args)


def published_counts(nodes: Sequence[Any]) -> dict[str, int]:
    """Messages per topic the ``nodes`` say they published (their summaries' ``published``)."""
    out: dict[str, int] = {}
    for node in nodes:
        for topic, count in node.summary().get("published", {}).items():
            out[topic] = out.get(topic, 0) + int(count)
    return out


def run_inprocess(
    params_file: str,
    overrides: Mapping[str, object] | None = None,
    domain_id: int | None = None,
    timeout_s: float = 120.0,
    collect: bool = True,
) -> InprocessResult:
    """Run road_profile, plant_simulator, controller and power_monitor in one Context (lockstep).

    The process's DDS profile is halfcar_ros's only if this is its first ``rclpy.init`` (or
    ``FASTRTPS_DEFAULT_PROFILES_FILE`` was set before that): Fast DDS reads profiles once per
    process, and with its defaults no history holds more than 5000 samples, so a run longer than
    5 s at 1 kHz would lose preloaded road rows and stop with a lockstep timeout at step 5000.
    """
    import rclpy

    args = ["--ros-args", "--params-file", params_file]
    for name, value in (overrides or {}).items():
        args += ["-p", f"{name}:={format_override(value)}"]
    context = local_context(args, domain_id)
    nodes: list[Any] = []
    collector: Collector | None = None
    executor = None
    try:
        _add_graph_nodes(nodes, context, params_file)
        if collect:
            collector = Collector(context, nodes[0].mode)
        executor = make_executor(context)
        for node in nodes:
            executor.add_node(node)
        wall = _run_to_end(Composed(context, executor, nodes), nodes, collector, timeout_s)
        if collector is not None:
            collector.drain(published_counts(nodes))
        return InprocessResult(
            topics={t: collector.array(t) for t in collector.rows} if collector is not None else {},
            summaries={node.get_name(): node.summary() for node in nodes},
            wall_time_s=wall,
            exit_codes={node.get_name(): node.exit_code for node in nodes},
            collector_errors=list(collector.errors) if collector is not None else [],
        )
    finally:
        if executor is not None:
            executor.shutdown()
        for node in nodes:
            node.destroy_node()
        if collector is not None:
            collector.node.destroy_node()
        rclpy.shutdown(context=context)


def _add_graph_nodes(nodes: list[Any], context: Any, params_file: str) -> None:
    """Create the four graph nodes into ``nodes``, one by one (so the caller destroys any made before a failure)."""
    from halfcar_ros.nodes.controller import ControllerNode
    from halfcar_ros.nodes.plant_simulator import PlantSimulatorNode
    from halfcar_ros.nodes.power_monitor import PowerMonitorNode
    from halfcar_ros.nodes.road_profile import RoadProfileNode

    for cls in (RoadProfileNode, PowerMonitorNode, ControllerNode, PlantSimulatorNode):
        nodes.append(cls(context=context, params_source=params_file))


def _run_to_end(composed: Composed, nodes: Sequence[Any], collector: Collector | None, timeout_s: float) -> float:
    """Step every node until all are done (failing those still running after ``timeout_s``); the wall time [s]."""
    started = time.monotonic()
    while not all(node.done for node in nodes):
        composed.step()
        if collector is not None:
            collector.take()
        if time.monotonic() - started > timeout_s:
            for node in nodes:
                if not node.done:
                    node.fail(f"in-process run did not finish within {timeout_s:g} s")
    return time.monotonic() - started
