"""Whether a recorded run is what it claims to be: complete (every step, every message) and, in realtime, not degraded.

*Complete*: the states are k = 0..N, each once and finite; the power rows and the road rows (where
recorded) are one per state; the bag holds every message the nodes published (the ``run_graph``
summary beside the bag, where there is one, says so per topic) and every command the plant applied
(its states say which); ``run_graph`` did not report a failure.  An incomplete run is refused by
``analyze`` unless ``--partial``.

*Degraded* (realtime only): the controller under test was not fully in the loop, so no claim about
it may be decided on the run (:func:`degradation`; the bound and its reasons are in
doc/timing-modes.md):

* a passive-fallback step (the state's ``passive_fallback``): one step of u = 0 in the seed
  scenario raises the peak heave acceleration six-fold;
* a held road row (the plant's ``road_holds``): the input is not the scenario's;
* more than :data:`MAX_LATE_COMMAND_SHARE` of the steps applied a command older than one period
  (the state's ``command_age``) with a force other than the on-time command's: 1 % of such steps
  move a_w by about 0.5 %, the claims' own margin (:func:`late_command_steps`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from halfcar_ros.analysis.runs import Run
from halfcar_ros.core.command_hold import applied_not_recorded, unrecorded_text
from halfcar_ros.core.params import ParamError

#: The share of realtime steps that may apply a command older than one period.
MAX_LATE_COMMAND_SHARE = 0.001
#: A command is late when its age exceeds this many periods (a normal one is exactly one old).
LATE_AGE_PERIODS = 1.5


def incomplete_reason(run_: Run, verdict: dict[str, Any]) -> str | None:
    """Why a run is not a complete, clean run of its parameters, or None (see the module docstring)."""
    reasons = []
    k = np.asarray(run_.topics["/halfcar/state"].get("k", ()), dtype=np.float64)
    # without recorded parameters (analysed with the defaults) the number of steps is not known
    n = run_.params.sim.steps if run_.params.source != "<defaults>" else (int(k.max()) if k.size else 0)
    have = int(np.unique(k).size)
    if have != n + 1 or (k.size and (k.min() != 0 or k.max() != n)):
        last = f"{k.max():g} (t = {k.max() * run_.params.sim.dt:.4g} s)" if k.size else "none"
        reasons.append(f"{have} of its {n + 1} states (last step {last})")
    if k.size > have:
        reasons.append(f"{k.size - have} states repeat a step index (a second publisher of /halfcar/state?)")
    for topic, what in (("/halfcar/power", "power rows"), ("/halfcar/road", "road rows")):
        rows = run_.topics.get(topic)
        if rows is not None and "k" in rows:
            got = int(np.unique(np.asarray(rows["k"])).size)
            if got != have:
                reasons.append(f"{got} {what} for {have} states (missing from the bag, or the node stopped early)")
    columns = np.column_stack([np.asarray(v, dtype=np.float64) for v in run_.topics["/halfcar/state"].values()])
    bad = int((~np.isfinite(columns)).any(axis=1).sum()) if columns.size else 0
    if bad:
        reasons.append(f"{bad} states with non-finite values (this package's plant stops instead of publishing one)")
    lacking = unrecorded_commands_text(run_.topics, run_.params.sim.dt)
    if lacking is not None:
        reasons.append(lacking)
    recording = verdict.get("recording")
    if isinstance(recording, dict) and recording.get("missing"):
        lost = {t: e.get("missing") for t, e in (recording.get("topics") or {}).items() if e.get("missing")}
        reasons.append("the bag lacks messages its nodes published: " + ", ".join(f"{t} {n}" for t, n in lost.items()))
    if verdict.get("ok") is False:
        reasons.append(f"run_graph reported: {verdict.get('error')}")
    return "; ".join(reasons) or None


def unrecorded_commands_text(topics: Mapping[str, Mapping[str, Any]], h: float) -> str | None:
    """One line on the commands the plant applied (by its recorded states) that the recorded
    ``/halfcar/command`` lacks (:func:`~halfcar_ros.core.command_hold.applied_not_recorded`), or None
    (none lacking, or no states or commands recorded)."""
    state, command = topics.get("/halfcar/state"), topics.get("/halfcar/command")
    if state is None or command is None or not {"t", "command_age", "passive_fallback"} <= set(state):
        return None
    lacking = applied_not_recorded(state["t"], state["command_age"], state["passive_fallback"], command["t"], h)
    return unrecorded_text(lacking) if lacking.size else None


def degradation(run_: Run, summary: dict[str, Any]) -> list[str]:
    """Why a realtime run is not a run of its controller (see the module docstring); [] if it is, or is lockstep."""
    if run_.params.sim.mode != "realtime" and run_.mode != "realtime":
        return []
    reasons = []
    state = run_.topics["/halfcar/state"]
    fallback = np.asarray(state.get("passive_fallback", ()), dtype=np.float64)
    steps = int(fallback.size) or 1
    passive = int((fallback > 0.5).sum())
    if passive:
        reasons.append(f"passive fallback on {passive} steps (the controller was not in the loop)")
    nodes = summary.get("nodes")
    plant = nodes.get("plant_simulator") if isinstance(nodes, dict) else None
    holds = _count(plant.get("road_holds")) if isinstance(plant, dict) else None
    if holds:
        reasons.append(f"the road was held on {holds} steps (a road row came late; the input is not the scenario's)")
    late = late_command_steps(state, run_.topics.get("/halfcar/command"), run_.params.sim.dt)
    if late > MAX_LATE_COMMAND_SHARE * steps:
        reasons.append(
            f"{late} steps ({100 * late / steps:.2f} %) applied a command older than one period "
            f"(bound {100 * MAX_LATE_COMMAND_SHARE:g} %)"
        )
    return reasons


def late_command_steps(state: Mapping[str, Any], command: Mapping[str, Any] | None, h: float) -> int:
    """The steps that applied a command older than one period *and* a force other than the on-time
    command's.  State k carries step k-1's age; on time, that step applies the command of
    ``t_(k-2)``.  A late step whose force equals that command's (the passive law's are all 0)
    changed nothing; one whose on-time command is not recorded counts as late."""
    ages = np.asarray(state.get("command_age", ()), dtype=np.float64)
    late = ages > LATE_AGE_PERIODS * h
    fields = ("t", "u_f", "u_r")
    if not late.any() or command is None or not set(fields) <= set(command) or not len(command["t"]):
        return int(late.sum())
    steps = np.round(np.asarray(command["t"], dtype=np.float64) / h).astype(np.int64)
    order = np.argsort(steps, kind="stable")
    steps = steps[order]
    u = np.column_stack([np.asarray(command[f], dtype=np.float64)[order] for f in fields[1:]])
    wanted = np.round(np.asarray(state["t"], dtype=np.float64)[late] / h).astype(np.int64) - 2
    at = np.clip(np.searchsorted(steps, wanted), 0, steps.size - 1)
    applied = np.column_stack([np.asarray(state[f], dtype=np.float64)[late] for f in fields[1:]])
    same = (steps[at] == wanted) & (u[at] == applied).all(axis=1)
    return int(late.sum() - same.sum())


def run_graph_summary(bag: str) -> dict[str, Any]:
    """The ``run_graph`` summary beside a bag ({} if there is none): a bag folder's own
    ``logs/summary.json``; for a bare ``.mcap`` file, the ``logs/`` beside it."""
    here = Path(bag)
    path = (here if here.is_dir() else here.parent) / "logs" / "summary.json"
    try:
        summary = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return summary if isinstance(summary, dict) else {}


def run_graph_verdict(summary: dict[str, Any]) -> dict[str, Any]:
    """The ``run`` part of a ``run_graph`` summary (:func:`run_graph_summary`; {} if it has none)."""
    verdict = summary.get("run", {})
    return verdict if isinstance(verdict, dict) else {}


def road_held_note(params: Any) -> str | None:
    """:func:`~halfcar_ros.core.roads.road_coverage_warning` for a run's parameters; None where the
    road is not a CSV file or the file cannot be read any more."""
    if params.road.type != "csv":
        return None
    from halfcar_ros.core.roads import make_road, road_coverage_warning

    try:
        return road_coverage_warning(make_road(params), params)
    except (ParamError, OSError, ValueError):
        return None


def _count(value: object) -> int | None:
    """``value`` as a count (a finite, non-negative whole number; not a bool), else None."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
        return None
    return int(value) if float(value).is_integer() else None


def realtime_timing_note(summary: dict[str, Any]) -> str | None:
    """A realtime run's timing from its ``run_graph`` summary, as one note: the plant's deadline
    misses and period error, the passive-fallback steps and, with ``--stall-probe``, how many
    misses fell in machine stalls.  None for other runs, or where the plant's figures are missing
    or not numbers (a summary is read, never trusted to be well formed)."""
    run = summary.get("run")
    nodes = summary.get("nodes")
    if not isinstance(run, dict) or run.get("mode") != "realtime" or not isinstance(nodes, dict):
        return None
    plant = nodes.get("plant_simulator")
    if not isinstance(plant, dict):
        return None
    ticks, misses = _count(plant.get("ticks")), _count(plant.get("deadline_misses"))
    if not ticks or misses is None:
        return None
    text = (
        f"realtime timing (run_graph): plant deadline misses {misses} of {ticks} ticks ({100 * misses / ticks:.3f} %)"
    )
    episodes = _count(plant.get("deadline_miss_episodes"))
    if episodes is not None and misses:
        text += f" in {episodes} episode{'s' if episodes != 1 else ''}"
    p99 = plant.get("period_error_p99_ms")
    if isinstance(p99, (int, float)) and not isinstance(p99, bool) and math.isfinite(p99):
        text += f", period error p99 {p99:.3f} ms"
    fallback = _count(plant.get("fallback_steps"))
    if fallback is not None:
        text += f", passive fallback on {fallback} steps"
    stalls = summary.get("machine_stalls")
    inside = _count(stalls.get("misses_in_machine_stalls")) if isinstance(stalls, dict) else None
    if misses and inside is not None:
        text += f"; {inside} of the misses during machine stalls (stall probe)"
        if isinstance(stalls, dict) and stalls.get("all_episodes_listed") is False:
            text += " (only the first episodes were listed)"
    return text
