"""``summary.json`` of a run: the run itself, every node's own summary, the warnings a reader must see."""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from halfcar_ros.core.command_hold import applied_not_recorded, unrecorded_text
from halfcar_ros.core.params import Params
from halfcar_ros.graph.machine_stalls import machine_stalls
from halfcar_ros.graph.processes import Proc, hung_in_teardown
from halfcar_ros.graph.recording_check import loss_text, order_text, recording_check
from halfcar_ros.nodes.names import RECORDER
from halfcar_ros.nodes.reports import read_summary, unacknowledged_text
from halfcar_ros.topics import COMMAND, STATE

#: A realtime run whose plant missed more of its ticks than this is flagged: the machine did not hold the rate.
LATE_TICKS_WARNING = 0.01
#: The warning of a process whose teardown hung (Fast DDS, rarely) after it had written its summary.
TEARDOWN_HUNG = "its teardown hung after its summary; its watchdog ended the process"


@dataclass
class RunRecord:
    """What the run itself reports besides its nodes (``summary.json``'s ``run``)."""

    params: Params
    domain_id: int
    record: bool
    wall_s: float
    failure: str | None
    faults: list[dict[str, Any]] = field(default_factory=list)
    shm_removed: dict[str, int] = field(default_factory=lambda: {"segments": 0, "freed_bytes": 0})
    notices: list[str] = field(default_factory=list)
    stall_probes: list[Path] | None = None
    two_hosts: dict[str, Any] | None = None
    #: ``--controller external``: the watch's record (label, expected name, the nodes on /halfcar/command)
    external: dict[str, Any] | None = None


def node_entry(folder: Path, p: Proc, node: str, warnings: list[str]) -> dict[str, Any]:
    """One node's entry: its process's exit, its own summary (not for a killed one) and the teardown."""
    entry: dict[str, Any] = {"exit_code": p.poll()}
    if p.killed:
        entry.update(killed=True, pid=p.popen.pid, log=p.log_path.name)
    else:
        entry.update(read_summary(folder, node) or {})
    if p.name != node:
        entry["process"] = p.name
    entry["process_exit_code"] = p.poll()  # "exit_code" is the node's own (its summary file), if any
    log = folder / p.log_path.name
    if not p.killed and log.is_file() and hung_in_teardown(log.read_text("utf-8", "replace")):
        entry["teardown_hung"] = True
        if node != p.hosts[0]:
            return entry  # one warning per process
        warnings.append(f"{p.name}: {TEARDOWN_HUNG} (exit code {p.poll()}; see {log.name})")
    if p.killed and node == RECORDER:
        warnings.append(
            f"the recorder was killed (injected fault): the bag is incomplete; run bag_repair {folder.parent}"
        )
    warnings.extend(text for text in (unacknowledged_warning(node, entry), rejoin_text(node, entry)) if text)
    holds = entry.get("road_holds") if node == "plant_simulator" else None
    if isinstance(holds, int) and holds > 0:
        warnings.append(
            f"plant_simulator: the road row was late on {holds} steps, and the road was held (frozen at the "
            "newest row) over them (road_holds)"
        )
    return entry


def unacknowledged_warning(node: str, entry: Mapping[str, Any]) -> str | None:
    """The warning of a node whose readers had not all acknowledged its last messages (``unacknowledged``)."""
    topics = entry.get("unacknowledged")
    if not isinstance(topics, list) or not topics:
        return None
    waited = entry.get("ack_wait_s")
    return f"{node}: {unacknowledged_text(topics, float(waited) if isinstance(waited, (int, float)) else 0.0)}"


def rejoin_text(node: str, entry: Mapping[str, Any]) -> str | None:
    """The warning for a node that started again on a new participant (``rejoins``, nodes.peer_probe), or None."""
    rejoins = entry.get("rejoins")
    if not isinstance(rejoins, int) or rejoins <= 0:
        return None
    times = "once" if rejoins == 1 else f"{rejoins} times"
    return (
        f"{node}: heard nothing from the plant and started again on a new participant {times} (rejoins; a Fast "
        "DDS shared-memory fault after a SIGKILL, doc/faults.md)"
    )


def cpu_usage(nodes: dict[str, Any]) -> dict[str, Any] | None:
    """The run's CPU: every process's CPU while it ran (counted once per process), over the plant's loop time.

    ``cores``: CPU seconds of all processes over the wall time of the plant's loop (its first step
    to its last); ``per_step_us``: the same over the plant's steps; ``by_process``: CPU seconds.
    None where the plant's loop figures are missing (it never started, or was killed).
    """
    plant = nodes.get("plant_simulator")
    wall = plant.get("loop_wall_s") if isinstance(plant, dict) else None
    steps = plant.get("steps_done") if isinstance(plant, dict) else None
    if not isinstance(wall, (int, float)) or not wall > 0 or not isinstance(steps, int) or steps <= 0:
        return None
    by_pid: dict[int, tuple[str, float]] = {}
    for name, entry in nodes.items():
        if not isinstance(entry, dict) or not isinstance(entry.get("pid"), int):
            continue
        cpu = entry.get("cpu_time_running_s")
        if not isinstance(cpu, (int, float)):
            continue
        owner = str(entry.get("process", name))
        previous = by_pid.get(entry["pid"])
        if previous is None or cpu > previous[1]:
            by_pid[entry["pid"]] = (owner, float(cpu))
    total = sum(cpu for _, cpu in by_pid.values())
    return {
        "cores": round(total / wall, 3),
        "cpu_s": round(total, 3),
        "loop_wall_s": wall,
        "per_step_us": round(1e6 * total / steps, 1),
        "by_process": {owner: round(cpu, 3) for owner, cpu in sorted(by_pid.values())},
    }


def cpu_text(usage: dict[str, Any]) -> str:
    """One line: cores used, CPU per step, and each process's share."""
    steps = usage["cpu_s"] / usage["per_step_us"] * 1e6 if usage["per_step_us"] else 0.0
    parts = ", ".join(f"{name} {1e6 * cpu / steps:.0f}" for name, cpu in usage["by_process"].items()) if steps else ""
    return (
        f"CPU: {usage['cores']:.2f} cores ({usage['cpu_s']:.2f} s of CPU in {usage['loop_wall_s']:.2f} s of the "
        f"plant's loop), {usage['per_step_us']:.0f} us per step ({parts})"
    )


def late_ticks_text(plant: Mapping[str, Any] | None, rate_hz: float, usage: Mapping[str, Any] | None) -> str | None:
    """The warning for a realtime plant that missed more than :data:`LATE_TICKS_WARNING` of its
    ticks (None where it did not, or has no tick counts: lockstep, a killed plant)."""
    if not isinstance(plant, Mapping):
        return None
    misses, ticks = plant.get("deadline_misses"), plant.get("ticks")
    if not isinstance(misses, (int, float)) or not isinstance(ticks, (int, float)) or ticks <= 0:
        return None
    if misses <= LATE_TICKS_WARNING * ticks:
        return None
    cpus = len(os.sched_getaffinity(0))
    used = ""
    if usage is not None:
        # more than the CPUs over the loop's wall time: the rest was done after the loop's end
        after = ": its observers worked on after the loop" if usage["cores"] > cpus else ""
        used = f" (the graph used {usage['cores']:.2f} cores of {cpus}{after})"
    return (
        f"plant_simulator: {int(misses)} of {int(ticks)} ticks ({100 * misses / ticks:.2f} %) missed their "
        f"deadline, more than {100 * LATE_TICKS_WARNING:g} %: the machine did not hold {rate_hz:g} Hz{used}; "
        "--stall-probe says which misses were the host's, --composed or a lower sim.rate_hz needs less CPU"
    )


def remote_nodes(two_hosts: Mapping[str, Any] | None) -> frozenset[str]:
    """The nodes of a two-host run on the other side of the link from the recorder (none on one host)."""
    placement: Mapping[str, Sequence[str]] = (two_hosts or {}).get("placement", {})
    return frozenset(n for names in placement.values() if "recorder" not in names for n in names)


def killed_writers_commands(check: dict[str, Any], bag_dir: Path, h: float, warnings: list[str]) -> None:
    """A controller was killed, so its commands have no count: check the bag's against the ones the
    plant applied (its recorded states say which), and count those it lacks in ``check``
    (``missing_of_killed_writers``: the fault's loss, a warning rather than the run's failure)."""
    from halfcar_ros.bag.reader import load_bag
    from halfcar_ros.bag.writer import BagError

    try:
        bag = load_bag(bag_dir, topics=[STATE.name, COMMAND.name])
        state, command = bag.topics[STATE.name], bag.topics[COMMAND.name]
    except (BagError, OSError, KeyError) as exc:
        warnings.append(f"the bag's commands could not be checked against the plant's states ({exc})")
        return
    lacking = applied_not_recorded(state["t"], state["command_age"], state["passive_fallback"], command["t"], h)
    if not lacking.size:
        return
    entry = check["topics"].setdefault(COMMAND.name, {"published": None, "recorded": int(command["t"].size)})
    entry["missing"] = (entry.get("missing") or 0) + int(lacking.size)
    entry["applied_not_recorded"] = {
        "count": int(lacking.size),
        "t_from": float(lacking[0]),
        "t_to": float(lacking[-1]),
    }
    check["missing"] += int(lacking.size)
    check["missing_of_killed_writers"] = int(lacking.size)
    check["complete"] = False
    warnings.append(unrecorded_text(lacking) + " (the bag is incomplete: analyze needs --partial)")


def write_run_summary(folder: Path, run: RunRecord, procs: Sequence[Proc]) -> dict[str, Any]:
    """Write and return ``summary.json``.

    A process killed by an injected fault writes no summary: it is listed as ``<node>.killed<i>``
    (exit code, pid, log); ``<node>`` is the instance that ran to the end (e.g. the restarted one).
    """
    nodes: dict[str, Any] = {}
    killed: dict[str, int] = {}
    warnings: list[str] = list(run.notices)
    for p in procs:
        for node in p.hosts:
            key = node
            if p.killed:
                killed[node] = killed.get(node, 0) + 1
                key = f"{node}.killed{killed[node]}"
            nodes[key] = node_entry(folder, p, node, warnings)
    params = run.params
    failure = run.failure
    usage = cpu_usage(nodes)
    realtime = params.sim.mode == "realtime"
    late = late_ticks_text(nodes.get("plant_simulator"), params.sim.rate_hz, usage) if realtime else None
    if late is not None:
        warnings.append(late)
    check = recording_check(nodes, remote_nodes(run.two_hosts)) if run.record else None
    if check is not None and any(name.startswith("controller.killed") for name in nodes):
        killed_writers_commands(check, folder.parent, params.sim.dt, warnings)
    lost_to_faults = check.get("missing_of_killed_writers", 0) if check is not None else 0
    if check is not None and check["missing"] > check["missing_over_link"] + lost_to_faults and failure is None:
        failure = loss_text(check)
    elif check is not None and check["missing_over_link"]:
        warnings.append(loss_text(check, over_link=True) + " (the bag is incomplete: analyze needs --partial)")
    if check is not None and check["out_of_order"]:
        warnings.append(order_text(check))
    summary: dict[str, Any] = {
        "run": {
            "mode": params.sim.mode,
            "controller": params.controller.algorithm if run.external is None else run.external["label"],
            "duration_s": params.sim.duration,
            "rate_hz": params.sim.rate_hz,
            "steps": params.sim.steps,
            "params_file": params.source,
            "domain_id": run.domain_id,
            "record": run.record,
            "wall_time_s": round(run.wall_s, 3),
            "ok": failure is None,
            "error": failure,
            "faults": run.faults,
            "warnings": warnings,
            # Fast DDS segments of dead processes removed from /dev/shm, before and after the run
            "shm_zombies_removed": run.shm_removed,
            # the bag against what the nodes published, per topic (recording runs)
            "recording": check,
            # every process's CPU over the plant's loop time (cpu_usage)
            "cpu": usage,
            # --controller external: every node seen publishing /halfcar/command (name, namespace,
            # whether it announced parameters on /halfcar/parameters); null for the graph's own controller
            "external_controller": run.external,
        },
        "nodes": nodes,
    }
    if run.two_hosts is not None:
        summary["two_hosts"] = run.two_hosts  # placement, discovery, the link's faults (graph/two_hosts.py)
    if run.stall_probes is not None:
        summary["machine_stalls"] = machine_stalls(nodes.get("plant_simulator", {}), run.stall_probes, warnings)
    (folder / "summary.json").write_text(json.dumps(summary, indent=1) + "\n", encoding="utf-8")
    return summary
