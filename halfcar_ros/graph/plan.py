"""A run of the node graph, validated before anything starts: :class:`RunPlan` from ``run_graph``'s options.

Every bad input is refused here, in one line, before a process starts: the params file and each
node's view of it with the overrides (as rcl will apply them), a CSV road, the output folder,
the options' ranges, the executables, and for ``--two-hosts`` that network namespaces can be made.
"""

from __future__ import annotations

import argparse
import os
from dataclasses import dataclass, field
from pathlib import Path

from halfcar_ros.cli.common import UsageError
from halfcar_ros.core.params import ParamError, Params
from halfcar_ros.core.roads import make_road, road_coverage_warning
from halfcar_ros.graph import stall_probe
from halfcar_ros.graph.dds_env import DEFAULT_DISCOVERY
from halfcar_ros.graph.external import split_controller
from halfcar_ros.graph.faults import Fault, parse_fault
from halfcar_ros.graph.link_schedule import LinkFaultPlan, parse_link_faults
from halfcar_ros.graph.netns import unavailable_reason
from halfcar_ros.graph.processes import executable, installed
from halfcar_ros.nodes.local_params import GRAPH_STATE_SUBSCRIBERS
from halfcar_ros.nodes.names import CONTROLLER, GRAPH_NODES, RECORDER, RIG_NODES
from halfcar_ros.nodes.ros_args import RosArgs, format_override, parse_value, prevalidate

#: The graph's nodes in start order (the recorder, when on, is started before them).
NODES = GRAPH_NODES
#: ``--composed``: the one process that runs the four nodes (``nodes/graph_container.py``) ...
CONTAINER = "graph_container"
#: ... or, where the controller is a process of its own (``--two-hosts``, ``--controller external``), the rig's three
RIG_CONTAINER = "rig_container"
#: Largest ROS_DOMAIN_ID: Fast DDS's port formula (7400 + 250 * id + offsets) must stay below 65536.
MAX_DOMAIN_ID = 232


@dataclass
class RunPlan:
    """Everything a run needs, checked: parameters, per-node overrides, processes, output, options."""

    params: Params
    params_file: Path
    overrides: dict[str, object]
    node_overrides: dict[str, dict[str, object]]
    out: Path
    record: bool
    domain_id: int
    executables: dict[str, Path]
    faults: list[Fault]
    #: /halfcar/state subscribers the plant waits for before step 0
    wait_for_subscribers: int
    timeout_s: float
    stall_probe: bool = False
    quiet: bool = False
    #: the graph's nodes of one host as one process (:data:`CONTAINER` or :data:`RIG_CONTAINER`)
    composed: bool = False
    warnings: list[str] = field(default_factory=list)
    #: ``--two-hosts``: the rig and the controller in two network namespaces (graph/two_hosts.py)
    two_hosts: bool = False
    discovery: str = DEFAULT_DISCOVERY
    link_faults: LinkFaultPlan = field(default_factory=LinkFaultPlan)
    #: ``--controller external[:NAME]``: NAME ("" for any node); None: the graph's own controller
    external: str | None = None

    @property
    def nodes(self) -> tuple[str, ...]:
        """The graph's nodes run_graph starts, in start order (the recorder aside): no controller if external."""
        return tuple(n for n in NODES if n != CONTROLLER or self.external is None)

    def processes(self) -> list[tuple[str, tuple[str, ...]]]:
        """The graph's processes in start order, each with the nodes it runs."""
        return processes(self.composed, self.external is not None, self.two_hosts)

    def node_args(self, node: str) -> list[str]:
        """``-p node:name:=value`` for every override of ``node``: rcl lets a node's own section of the
        params file win over a plain ``-p``, and run_graph's options must win over the file."""
        out: list[str] = []
        for key, value in {**self.overrides, **self.node_overrides.get(node, {})}.items():
            out += ["-p", f"{node}:{key}:={format_override(value)}"]
        return out

    def command(self, process: str, hosts: tuple[str, ...] = ()) -> list[str]:
        """The command line of ``process`` (running ``hosts``), as ``ros2 run halfcar_ros <process> --ros-args ...``."""
        args: list[str] = []
        for node in hosts or (process,):
            args += self.node_args(node)
            if node == "plant_simulator":
                args += ["-p", f"{node}:wait_for_subscribers:={self.wait_for_subscribers}"]
            if node == RECORDER:
                args += ["-p", f"{RECORDER}:output:={self.out}"]
        return [str(self.executables[process]), "--ros-args", "--params-file", str(self.params_file), *args]


def processes(composed: bool, external: bool, two_hosts: bool) -> list[tuple[str, tuple[str, ...]]]:
    """The graph's processes in start order, each with the nodes it runs: one per node; composed, one
    container (the controller its own process where it is on another host, none where it is external)."""
    nodes = RIG_NODES if external else NODES
    if not composed:
        return [(name, (name,)) for name in nodes]
    if not external and not two_hosts:
        return [(CONTAINER, NODES)]
    return [*([] if external else [(CONTROLLER, (CONTROLLER,))]), (RIG_CONTAINER, RIG_NODES)]


def default_domain_id() -> int:
    """``$HALFCAR_DOMAIN_ID`` or 50 + pid % 50 (so parallel runs rarely share a domain)."""
    env = os.environ.get("HALFCAR_DOMAIN_ID")
    if env:
        try:
            value = int(env)
        except ValueError:
            raise UsageError(f"HALFCAR_DOMAIN_ID='{env}': allowed: an integer 0..{MAX_DOMAIN_ID}") from None
        if not 0 <= value <= MAX_DOMAIN_ID:
            raise UsageError(f"HALFCAR_DOMAIN_ID={value}: allowed: an integer 0..{MAX_DOMAIN_ID}")
        return value
    return 50 + os.getpid() % 50


def split_overrides(args: argparse.Namespace) -> tuple[dict[str, object], dict[str, dict[str, object]]]:
    """``-p NAME:=VALUE`` (every node) and ``-p NODE:NAME:=VALUE`` (one node), with the options that set parameters."""
    law, external = split_controller(args.controller) if args.controller else (None, None)
    overrides: dict[str, object] = {}
    node_overrides: dict[str, dict[str, object]] = {}
    for item in args.param:
        name, sep, text = item.partition(":=")
        if not sep or not name or not text:
            raise UsageError(f"-p {item}: expected NAME:=VALUE or NODE:NAME:=VALUE (a value after :=)")
        node, colon, local_name = name.rpartition(":")
        if colon:
            if node not in (*NODES, RECORDER) or not local_name:
                raise UsageError(f"-p {item}: NODE:NAME:=VALUE needs NODE one of {', '.join((*NODES, RECORDER))}")
            if node == CONTROLLER and external is not None:
                raise UsageError(
                    f"-p {item}: the controller is external (--controller {args.controller}); set it there"
                )
            node_overrides.setdefault(node, {})[local_name] = parse_value(text)
            continue
        overrides[name] = parse_value(text)
    if law is not None:
        overrides["controller.algorithm"] = law
        # as the controller's own -p: wins over the file's controller section
        node_overrides.setdefault(CONTROLLER, {})["controller.algorithm"] = law
    if args.mode:
        overrides["sim.mode"] = args.mode
    if args.duration is not None:
        overrides["sim.duration"] = float(args.duration)
    if args.fifo_priority is not None:
        for name in ("plant_simulator", CONTROLLER) if external is None else ("plant_simulator",):
            node_overrides.setdefault(name, {})["sched_fifo_priority"] = args.fifo_priority
    return overrides, node_overrides


def effective_params(
    params_file: Path,
    overrides: dict[str, object],
    node_overrides: dict[str, dict[str, object]],
    record: bool,
    nodes: tuple[str, ...] = NODES,
) -> Params:
    """The run's parameters (the plant's view, with the controller's law), after validating every node's view."""
    views: dict[str, Params] = {}
    for name in (*nodes, RECORDER) if record else nodes:
        ros_args = RosArgs([str(params_file)], {}, {name: {**overrides, **node_overrides.get(name, {})}})
        views[name] = prevalidate(name, ros_args)[0]
    if CONTROLLER not in views:  # an external controller: its law is its own
        return views["plant_simulator"]
    algorithm = views[CONTROLLER].controller.algorithm  # the law the controller node will run
    return views["plant_simulator"].with_values(runnable=True, **{"controller.algorithm": algorithm})


def check_options(args: argparse.Namespace) -> None:
    """The options' own ranges (UsageError, one line)."""
    if args.fifo_priority is not None and not 0 <= args.fifo_priority <= 99:
        raise UsageError(f"--fifo-priority {args.fifo_priority}: allowed: an integer 0..99")
    if args.timeout is not None and not 0.0 < args.timeout < float("inf"):
        raise UsageError(f"--timeout {args.timeout:g}: allowed: a finite number of seconds > 0")
    if args.extra_subscribers < 0:
        raise UsageError(f"--extra-subscribers {args.extra_subscribers}: allowed: an integer >= 0")
    if args.stall_probe and (args.fifo_priority or 0) >= stall_probe.PROBE_PRIORITY:
        raise UsageError(
            f"--fifo-priority {args.fifo_priority} with --stall-probe: allowed: below {stall_probe.PROBE_PRIORITY}, "
            "the probes' priority (else the graph itself would hold them off)"
        )


def check_two_hosts(args: argparse.Namespace) -> LinkFaultPlan:
    """The link faults' values; they and ``--discovery`` need ``--two-hosts``, which needs namespaces."""
    link_faults = parse_link_faults(args.link_loss, args.link_partition, args.link_rate)
    if not args.two_hosts:
        given = [*link_faults.given(), *(["--discovery"] if args.discovery is not None else [])]
        if given:
            raise UsageError(f"{given[0]}: allowed with --two-hosts only (it acts on the link between the hosts)")
        return link_faults
    reason = unavailable_reason()
    if reason is not None:
        raise UsageError(f"--two-hosts: {reason}")
    return link_faults


def check_out(out: Path) -> None:
    """``--out`` must be a new folder in a writable one."""
    if out.exists():
        raise UsageError(f"--out {out} already exists; choose a new folder")
    if not out.parent.exists():
        raise UsageError(f"--out {out}: parent folder {out.parent} does not exist")
    if not out.parent.is_dir():
        raise UsageError(f"--out {out}: {out.parent} is not a folder")
    if not os.access(out.parent, os.W_OK):
        raise UsageError(f"--out {out}: parent folder {out.parent} is not writable")


def make_plan(args: argparse.Namespace) -> RunPlan:
    """The validated plan of ``run_graph``'s options; UsageError or ParamError (one line) on bad input."""
    check_options(args)
    link_faults = check_two_hosts(args)
    params_file = Path(args.params).resolve()
    record = args.record if args.record is not None else installed(RECORDER)
    overrides, node_overrides = split_overrides(args)
    external = split_controller(args.controller)[1] if args.controller else None
    if external is not None and args.two_hosts:
        raise UsageError(
            f"--two-hosts with --controller {args.controller}: the second host runs the graph's own controller; "
            "leave out --two-hosts"
        )
    nodes = tuple(n for n in NODES if n != CONTROLLER or external is None)
    procs = processes(args.composed, external is not None, args.two_hosts)
    # a fault acts on a whole process: a node that shares one is not a target
    alone = tuple(name for name, hosts in procs if hosts == (name,))
    try:
        params = effective_params(params_file, overrides, node_overrides, record, nodes)
        road_warning = road_coverage_warning(make_road(params), params)  # reads and checks a CSV road file
    except ParamError as exc:
        raise ParamError(exc.source.replace(str(params_file), args.params), exc.param, exc.message) from None
    if args.stall_probe and params.sim.mode != "realtime":
        raise UsageError("--stall-probe: allowed in realtime runs only (a lockstep run has no deadlines)")
    out = Path(args.out)
    check_out(out)
    faults = [parse_fault("kill", t, (*alone, RECORDER)) for t in args.kill] + [
        parse_fault("restart", t, alone) for t in args.restart
    ]
    domain_id = args.domain_id if args.domain_id is not None else default_domain_id()
    if not 0 <= domain_id <= MAX_DOMAIN_ID:
        raise UsageError(f"--domain-id {domain_id}: allowed: an integer 0..{MAX_DOMAIN_ID}")
    names = tuple(name for name, _ in procs)
    names = (*names, RECORDER) if record else names
    own = GRAPH_STATE_SUBSCRIBERS
    return RunPlan(
        params=params,
        params_file=params_file,
        overrides=overrides,
        node_overrides=node_overrides,
        out=out,
        record=record,
        domain_id=domain_id,
        executables={name: executable(name) for name in names},
        faults=faults,
        wait_for_subscribers=own + (1 if record else 0) + args.extra_subscribers,
        timeout_s=args.timeout if args.timeout is not None else 120.0 + 20.0 * params.sim.duration,
        stall_probe=args.stall_probe,
        quiet=args.quiet,
        composed=args.composed,
        warnings=[road_warning] if road_warning is not None else [],
        two_hosts=args.two_hosts,
        discovery=args.discovery or DEFAULT_DISCOVERY,
        link_faults=link_faults,
        external=external,
    )
