"""``main()`` of a node: validate the command line, start rclpy, run the node's loop, stop cleanly.

:func:`run_node` in steps: pre-validate ``--params-file`` and ``-p name:=value`` with the core
loader *before* ``rclpy.init`` (a bad value is one line and exit code 2, never rclpy's traceback);
take SCHED_FIFO where the node runs realtime; start rclpy with SIGINT/SIGTERM turned into a clean
stop; build the node; run it (an ``EventsExecutor`` spun in our own loop, or in realtime the
node's :class:`~halfcar_ros.nodes.rate_loop.RateLoop`); wait for the last acknowledgements; log
and write the summary; tear down under a watchdog.  A node that hears nothing from a peer that is
there (:mod:`~halfcar_ros.nodes.peer_probe`) is built again on a new participant, at most
:data:`MAX_REJOINS` times (then it goes on with the last one, as it would without the probe).
"""

from __future__ import annotations

import os
import signal
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.exceptions import ParameterException
from rclpy.executors import Executor
from rclpy.experimental.events_executor import EventsExecutor
from rclpy.signals import SignalHandlerOptions

from halfcar_ros.core.params import ParamError, Params
from halfcar_ros.nodes.base import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK, HalfcarNode
from halfcar_ros.nodes.composed import Composed
from halfcar_ros.nodes.local_params import local_specs
from halfcar_ros.nodes.middleware import profile_limit_warning, use_halfcar_dds_profile
from halfcar_ros.nodes.qos import LOCKSTEP_DEPTH, REALTIME_DEPTH
from halfcar_ros.nodes.reports import write_summary
from halfcar_ros.nodes.ros_args import RosArgs, help_requested, parse_ros_args, prevalidate
from halfcar_ros.nodes.scheduling import auto_cpus, drop_realtime_priority, fifo_priority, take_cpus, take_fifo
from halfcar_ros.nodes.teardown import destroy_entities, shutdown_quietly

#: How many times a process's nodes may start again on a new participant (:mod:`~halfcar_ros.nodes.peer_probe`).
MAX_REJOINS = 3


class StopFlag:
    """Set by SIGINT / SIGTERM: the node's loop ends and the node stops cleanly."""

    def __init__(self) -> None:
        self.set = False

    def __call__(self, _signum: int = 0, _frame: object = None) -> None:
        self.set = True


def one_line(text: object) -> str:
    """``text`` with every run of whitespace (newlines too) as one space."""
    return " ".join(str(text).split())


def usage(node_name: str, doc: str) -> str:
    first = (doc or "").strip().splitlines()[0] if doc else node_name
    return (
        f"usage: ros2 run halfcar_ros {node_name} [--ros-args --params-file FILE] [-p name:=value ...]\n"
        f"  {first}\n"
        f"  Parameters: every name of doc/parameters.md (dotted, e.g. sim.mode); see config/halfcar.yaml."
    )


def error_line(prog: str, text: object) -> None:
    """``prog: error: text`` on stderr, one line."""
    print(f"{prog}: error: {one_line(text)}", file=sys.stderr, flush=True)


def new_context(args: Sequence[str]) -> Context:
    """``rclpy.init`` on a new Context (a new DDS participant) without rclpy's signal handlers.

    The process's DDS profile is set first (:func:`halfcar_ros.nodes.middleware.use_halfcar_dds_profile`).
    """
    use_halfcar_dds_profile()
    context = Context()
    rclpy.init(args=list(args), context=context, signal_handler_options=SignalHandlerOptions.NO)
    return context


def init_rclpy(args: Sequence[str]) -> tuple[Context, StopFlag]:
    """:func:`new_context`, with SIGINT/SIGTERM setting the returned flag."""
    context = new_context(args)
    stop = StopFlag()
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    return context, stop


def make_executor(context: Context) -> Executor:
    """The executor of every node here: rclpy's EventsExecutor (several times faster than SingleThreaded)."""
    return EventsExecutor(context=context)


def build_node(
    prog: str, factory: Callable[..., HalfcarNode], ros_args: RosArgs, context: Context
) -> HalfcarNode | None:
    """The node from ``factory`` with the last params file as its source, or None after a one-line error."""
    try:
        source = ros_args.params_files[-1] if ros_args.params_files else None
        base_dir = Path(source).resolve().parent if source else None
        return factory(context=context, params_source=source, base_dir=base_dir)
    except (ParamError, ParameterException) as exc:
        error_line(prog, exc)
        return None


def spin_events(executor: Executor, should_stop: Callable[[], bool], timeout_s: float = 0.05) -> None:
    """Handle events until ``should_stop()``; ``spin_once`` in our own loop."""
    while not should_stop():
        executor.spin_once(timeout_sec=timeout_s)


def spin_some(executor: Executor, timeout_s: float = 0.002) -> None:
    """One event of the executor (waiting at most ``timeout_s``), then every halfcar node's turn to take its inputs.

    For tests and tools that drive nodes of one process by hand; a node's own run is
    :func:`run_loop`'s.
    """
    executor.spin_once(timeout_sec=timeout_s)
    for node in executor.get_nodes():
        if isinstance(node, HalfcarNode) and not node.done:
            node.on_wake()


def spin_until(executor: Executor, condition: Callable[[], bool], timeout_s: float) -> bool:
    """:func:`spin_some` until ``condition()`` or ``timeout_s`` [s] have passed; ``condition()``'s last value.

    For waits in tests and tools that must neither hang nor sleep longer than needed.
    """
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        spin_some(executor)
    return bool(condition())


def requested_priority(node_name: str, local: dict[str, object], mode: str) -> int:
    """The node's SCHED_FIFO priority from its ``sched_fifo_priority`` parameter (0 where it has none)."""
    spec = local_specs(node_name).get("sched_fifo_priority")
    value = local.get("sched_fifo_priority", spec.default if spec is not None else 0)
    return fifo_priority(node_name, int(value) if isinstance(value, (int, float)) else 0, mode)


def requested_cpus(views: Mapping[str, tuple[Params, dict[str, object]]]) -> set[int] | None:
    """The CPUs the process of ``views``' nodes is pinned to: with ``cpu_affinity`` auto for all of them,
    :func:`~halfcar_ros.nodes.scheduling.auto_cpus`; else (one says none, the default) no pinning."""
    if any(local.get("cpu_affinity", "none") != "auto" for _params, local in views.values()):
        return None
    mode = next(iter(views.values()))[0].sim.mode
    return auto_cpus(views, mode, os.sched_getaffinity(0))


def run_loop(nodes: Sequence[HalfcarNode], executor: Executor, context: Context, stop: StopFlag) -> None:
    """The nodes' run (:class:`~halfcar_ros.nodes.composed.Composed`) until they are done; a signal finishes them."""
    Composed(context, executor, nodes).run(lambda: stop.set)
    for node in nodes:
        if stop.set and not node.done:
            node.extra["stopped_by_signal"] = True
            node.finish()


def report_end(node: HalfcarNode) -> None:
    """Wait for the last acknowledgements, then log and write the summary."""
    node.final_flush()
    text = node.summary_text()
    node.log("info", text)
    write_summary({**with_cpu_per_step(node.summary()), "summary_line": text.removeprefix("summary: ")})


def with_cpu_per_step(summary: dict[str, Any]) -> dict[str, Any]:
    """The summary with ``cpu_per_step_us``: the process's CPU while it ran over the run's steps, and its ``pid``
    (the nodes of one process share it: count a process's CPU once)."""
    steps = summary.get("steps_done") if isinstance(summary.get("steps_done"), int) else summary.get("steps")
    running = summary.get("cpu_time_running_s")
    if isinstance(steps, int) and steps > 0 and isinstance(running, (int, float)):
        summary["cpu_per_step_us"] = round(1e6 * running / steps, 2)
    summary["pid"] = os.getpid()
    return summary


def run_node(
    node_name: str, factory: Callable[..., HalfcarNode], argv: Sequence[str] | None = None, doc: str = ""
) -> int:
    """``main()`` of a node: validate parameters, spin, stop cleanly; return the exit code."""
    return run_nodes(node_name, {node_name: factory}, argv, doc)


def run_nodes(
    prog: str, factories: Mapping[str, Callable[..., HalfcarNode]], argv: Sequence[str] | None = None, doc: str = ""
) -> int:
    """``main()`` of a process of one or several nodes (by name): the process's exit code (the worst node's)."""
    args = list(sys.argv if argv is None else argv)
    if help_requested(args):
        print(usage(prog, doc))
        return EXIT_OK
    try:
        ros_args = parse_ros_args(args)
        views = {name: prevalidate(name, ros_args) for name in factories}
    except ParamError as exc:
        error_line(prog, exc)
        return EXIT_BAD_INPUT
    priority = max(requested_priority(name, local, params.sim.mode) for name, (params, local) in views.items())
    sched_note = take_fifo(priority)  # before rclpy.init: the DDS threads created there inherit it
    cpu_note = take_cpus(requested_cpus(views))  # the same
    sched_note = "; ".join(note for note in (sched_note, cpu_note) if note)
    try:
        context, stop = init_rclpy(args)
    except Exception as exc:  # RCLError: rcl's own parse of --ros-args, or of ROS_* variables
        if priority:
            drop_realtime_priority()
        error_line(
            prog,
            f"rclpy.init failed ({one_line(exc).split(', at ')[0]}); check the --ros-args ([--params-file FILE] "
            "[-p name:=value] ...) and the ROS_* environment variables (ROS_DOMAIN_ID: an integer)",
        )
        return EXIT_BAD_INPUT
    nodes: list[HalfcarNode] = []
    executor: Executor | None = None
    retired: list[Context] = []  # the participants left by rejoins: shut down at the end
    code = EXIT_OK
    try:
        while True:
            built = build_nodes(factories, ros_args, context)
            if built is None:
                return EXIT_BAD_INPUT
            nodes, executor = built, make_executor(context)
            for node in nodes:
                if retired:
                    node.extra["rejoins"] = len(retired)
                node.may_rejoin = len(retired) < MAX_REJOINS
            start_lines(nodes, executor, sched_note)
            run_loop(nodes, executor, context, stop)
            if not wants_rejoin(nodes, stop):
                break
            destroy_entities(executor, nodes)  # first: a node's name has one /rosout publisher per process
            nodes, executor = [], None
            retired.append(context)  # open until the end: the new participant takes new ports, not these
            context = new_context(args)
        if priority:
            drop_realtime_priority()  # the run is over: the end and the teardown need no SCHED_FIFO
        for node in nodes:
            report_end(node)
        code = max(node.exit_code for node in nodes)
    except KeyboardInterrupt:  # a second Ctrl-C during shutdown
        code = EXIT_OK
    finally:
        failing = sys.exc_info()[0] is not None  # an exception on its way out: Python would exit 1
        shutdown_quietly(executor, nodes, [context, *retired], lambda: EXIT_FAILED if failing else code, prog)
    return code


def build_nodes(
    factories: Mapping[str, Callable[..., HalfcarNode]], ros_args: RosArgs, context: Context
) -> list[HalfcarNode] | None:
    """The process's nodes on ``context``, or None after a one-line error."""
    nodes: list[HalfcarNode] = []
    for name, factory in factories.items():
        node = build_node(name, factory, ros_args, context)
        if node is None:
            return None
        nodes.append(node)
    return nodes


def start_lines(nodes: Sequence[HalfcarNode], executor: Executor, sched_note: str) -> None:
    """The nodes on the executor, each with its start-up line."""
    for node in nodes:
        executor.add_node(node)
        start_line(node, sched_note)


def wants_rejoin(nodes: Sequence[HalfcarNode], stop: StopFlag) -> bool:
    """Whether the loop ended for a new participant (:mod:`~halfcar_ros.nodes.peer_probe`): every node of the
    process is then built again on it (a container's nodes share one participant, and hear each other in it)."""
    return not stop.set and any(node.rejoin_reason for node in nodes)


def start_line(node: HalfcarNode, sched_note: str) -> None:
    """The node's one start-up line (and a warning if the DDS profile in effect caps the histories)."""
    if sched_note:
        node.extra["scheduling"] = sched_note
    node.log("info", node.startup_text() + (f"; {sched_note}" if sched_note else ""))
    dds_warning = profile_limit_warning(use_halfcar_dds_profile(), max(LOCKSTEP_DEPTH, REALTIME_DEPTH))
    if dds_warning:
        node.log("warning", dds_warning)
