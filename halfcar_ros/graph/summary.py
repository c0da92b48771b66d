"""``summary.json`` of a run: the run itself, every node's own summary, the warnings a reader must see."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from halfcar_ros.core.params import Params
from halfcar_ros.graph.machine_stalls import machine_stalls
from halfcar_ros.graph.processes import Proc, hung_in_teardown
from halfcar_ros.nodes.reports import read_summary

RECORDER = "recorder"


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


def node_entry(folder: Path, p: Proc, warnings: list[str]) -> dict[str, Any]:
    """One process's entry: its exit, its own summary (not for a killed one) and its teardown."""
    entry: dict[str, Any] = {"exit_code": p.poll()}
    if p.killed:
        entry.update(killed=True, pid=p.popen.pid, log=p.log_path.name)
    else:
        entry.update(read_summary(folder, p.name) or {})
    entry["process_exit_code"] = p.poll()  # "exit_code" is the node's own (its summary file), if any
    log = folder / p.log_path.name
    if not p.killed and log.is_file() and hung_in_teardown(log.read_text("utf-8", "replace")):
        entry["teardown_hung"] = True
        warnings.append(
            f"{p.name}: its teardown hung after its summary; its watchdog ended the process "
            f"(exit code {p.poll()}; see {log.name})"
        )
    if p.killed and p.name == RECORDER:
        warnings.append(
            f"the recorder was killed (injected fault): the bag is incomplete; run bag_repair {folder.parent}"
        )
    holds = entry.get("road_holds") if p.name == "plant_simulator" else None
    if isinstance(holds, int) and holds > 0:
        warnings.append(
            f"plant_simulator: the road row was late on {holds} steps, and the road was held (frozen at the "
            "newest row) over them (road_holds)"
        )
    return entry


def write_run_summary(folder: Path, run: RunRecord, procs: Sequence[Proc]) -> dict[str, Any]:
    """Write and return ``summary.json``.

    A process killed by an injected fault writes no summary: it is listed as ``<node>.killed<i>``
    (exit code, pid, log); ``<node>`` is the instance that ran to the end (e.g. the restarted one).
    """
    nodes: dict[str, Any] = {}
    killed: dict[str, int] = {}
    warnings: list[str] = list(run.notices)
    for p in procs:
        key = p.name
        if p.killed:
            killed[p.name] = killed.get(p.name, 0) + 1
            key = f"{p.name}.killed{killed[p.name]}"
        nodes[key] = node_entry(folder, p, warnings)
    params = run.params
    summary: dict[str, Any] = {
        "run": {
            "mode": params.sim.mode,
            "controller": params.controller.algorithm,
            "duration_s": params.sim.duration,
            "rate_hz": params.sim.rate_hz,
            "steps": params.sim.steps,
            "params_file": params.source,
            "domain_id": run.domain_id,
            "record": run.record,
            "wall_time_s": round(run.wall_s, 3),
            "ok": run.failure is None,
            "error": run.failure,
            "faults": run.faults,
            "warnings": warnings,
            # Fast DDS segments of dead processes removed from /dev/shm, before and after the run
            "shm_zombies_removed": run.shm_removed,
        },
        "nodes": nodes,
    }
    if run.two_hosts is not None:
        summary["two_hosts"] = run.two_hosts  # placement, discovery, the link's faults (graph/two_hosts.py)
    if run.stall_probes is not None:
        summary["machine_stalls"] = machine_stalls(nodes.get("plant_simulator", {}), run.stall_probes, warnings)
    (folder / "summary.json").write_text(json.dumps(summary, indent=1) + "\n", encoding="utf-8")
    return summary
