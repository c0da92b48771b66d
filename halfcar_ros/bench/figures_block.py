"""The bench's headline figures as the table of doc/performance.md (between its markers) and one README line.

``make bench`` writes them from the results of the same run, each figure with its baseline and
goal, and the commit and time it was measured at: the pages never carry figures of another run.
"""

from __future__ import annotations

import subprocess
from collections.abc import Mapping
from pathlib import Path
from typing import Any

BEGIN, END = "<!-- bench:begin -->", "<!-- bench:end -->"
README_BEGIN, README_END = "<!-- bench:readme:begin -->", "<!-- bench:readme:end -->"


def commit(root: Path) -> str:
    """The short commit of ``root`` (with ``+changes`` when the tree differs from it), or ``unknown``."""
    try:
        head = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, check=True).stdout.strip()  # fmt: skip
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("+changes" if dirty else "")


def _g(section: Mapping[str, Any], *keys: str) -> Any:
    value: Any = section
    for key in keys:
        if not isinstance(value, Mapping) or key not in value:
            return None
        value = value[key]
    return value


def _num(value: Any, fmt: str) -> str:
    return format(value, fmt) if isinstance(value, (int, float)) else "n/a"


def _runs(values: Any, fmt: str) -> str:
    return ", ".join(_num(v, fmt) for v in values)


def _pct(value: Any, fmt: str) -> str:
    """A fraction as a percentage (``n/a`` for a run that did not measure it)."""
    return _num(100 * value, fmt) if isinstance(value, (int, float)) else "n/a"


def _failures(failures: Any, runs: int) -> str:
    """``; N of M runs failed (the first one's error line)``, or nothing when every run completed."""
    if not failures:
        return ""
    first = str(failures[0]).replace("|", "/")
    first = first if len(first) <= 160 else first[:157] + "..."
    return f"; **{len(failures)} of {runs} runs failed** ({first})"


def _goal(met: Any) -> str:
    return "**met**" if met is True else ("not met" if met is False else "")


def lockstep_rows(graph: Mapping[str, Any], form: str, recorded: bool) -> list[str]:
    """The step over the ping-pong and the CPU per step of ``form``'s lockstep runs (goals: unrecorded)."""
    goals = graph.get("goals", {}) if not recorded else {}
    lock = _g(graph, "lockstep", f"{form}_recorded" if recorded else form) or {}
    runs = lock.get("runs") or []
    what = "recorded" if recorded else "without the recorder"
    ratio = goals.get(f"lockstep_over_ping_pong[{form}]", {})
    cpu = goals.get(f"lockstep_cpu_us_per_step[{form}]", {})
    by_process = ", ".join(f"{k} {v:.0f}" for k, v in (lock.get("cpu_us_per_step_by_process") or {}).items())
    if lock.get("cpu_over_ping_pong_cpu") is not None:
        by_process += f"; {lock['cpu_over_ping_pong_cpu']:.2f}x the ping-pong's"
    return [
        f"| lockstep step, {form} processes, {what} ({len(runs)} runs of {graph['lockstep']['duration_s']:g} s) "
        f"| {_num(lock.get('ratio_median'), '.2f')}x the ping-pong (runs: "
        f"{', '.join(_num(r['ratio'], '.2f') for r in runs)}; steps "
        f"{', '.join(_num(r['step_time_us'], '.0f') for r in runs)} us{_failures(lock.get('failures'), len(runs))}) "
        "| two-process EventsExecutor ping-pong "
        f"before each run: {', '.join(_num(r['ping_pong_us'], '.0f') for r in runs)} us "
        f"| {'<= 1.3x: ' + _goal(ratio.get('met')) if not recorded else ''} |",
        f"| lockstep CPU per step, {form} processes, {what} | {_num(lock.get('cpu_us_per_step_median'), '.0f')} us "
        f"({by_process}) "
        "| the ping-pong's CPU per round trip, both ends: "
        f"{_num(lock.get('ping_pong_cpu_us_per_round_trip_median'), '.0f')} us "
        f"| {'<= 400 us: ' + _goal(cpu.get('met')) if not recorded else ''} |",
    ]


def graph_rows(graph: Mapping[str, Any]) -> list[str]:
    rows = []
    goals = graph.get("goals", {})
    for form in ("separate", "composed"):
        rows += lockstep_rows(graph, form, recorded=False) + lockstep_rows(graph, form, recorded=True)
    for label, text in (("alone", "alone"), ("two_hogs", "beside two CPU hogs")):
        for form in ("separate", "composed"):
            rt = _g(graph, "realtime", f"{form}_{label}") or {}
            key = f"[{form},{label}]"
            names = ("cores", "p99_ms", "miss_fraction", "fallback_fraction", "incomplete_bags")
            met = [goals.get(f"realtime_{name}{key}", {}).get("met") for name in names]
            misses = ", ".join(_pct(m, ".3f") for m in rt.get("deadline_miss_fraction_by_run") or [])
            complete = rt.get("recording_complete_by_run") or []
            rows.append(
                f"| realtime 1 kHz, {form} processes, {text} ({len(rt.get('cores_by_run') or [])} runs of "
                f"{graph['realtime']['duration_s']:g} s, recorded) | {_num(rt.get('cores'), '.2f')} cores; "
                f"period error p99 {_num(rt.get('period_error_p99_ms'), '.3f')} ms; misses {misses} %; passive steps "
                f"{rt.get('fallback_steps_by_run')}; bags complete {sum(bool(c) for c in complete)} of {len(complete)}"
                f"{_failures(rt.get('failures'), len(complete))} | | cores <= 0.6: {_goal(met[0])}; "
                f"p99 <= 0.2 ms: {_goal(met[1])}; misses <= 0.1 %: {_goal(met[2])}; "
                f"passive <= 0.5 %: {_goal(met[3])}; no message lost: {_goal(met[4])} |"
            )
    return rows


def stall_probed_row(graph: Mapping[str, Any]) -> list[str]:
    """The probed realtime runs: how much of the plant's misses the machine's stalls explain."""
    runs = _g(graph, "realtime", "stall_probed", "runs") or []
    if not runs:
        return []
    outside = [r.get("deadline_miss_fraction_outside_machine_stalls") for r in runs]
    worst = max((o for o in outside if o is not None), default=None)
    pct = ", ".join(_pct(r.get("deadline_miss_fraction"), ".2f") for r in runs)
    out = ", ".join(_pct(o, ".3f") for o in outside)
    failed = _failures([r["failed"] for r in runs if r.get("failed")], len(runs))
    stalls = ", ".join(
        f"{r.get('machine_stalls_seen')} (max {_num(r.get('machine_stall_max_ms'), '.1f')} ms)" for r in runs
    )
    return [
        f"| realtime 1 kHz, separate processes, `--stall-probe` ({len(runs)} runs of "
        f"{graph['realtime']['duration_s']:g} s, recorded) | misses {pct} %; outside the machine's stalls {out} %"
        f"{failed} | "
        f"the probes' stalls per run: {stalls} "
        f"| outside stalls <= 0.1 %: {_goal(False if failed else _at_most(worst, 0.001))} |"
    ]


def two_host_rows(section: Mapping[str, Any]) -> list[str]:
    """The two-host lockstep ratio of each form of the rig and the realtime command age over the veth link."""
    rt = section.get("realtime") or {}
    rows = []
    for key, form in (("lockstep", "separate processes"), ("lockstep_composed", "the rig composed")):
        lock = section.get(key)
        if not lock:
            continue
        runs = len(lock.get("ratio_by_run") or [])
        rows.append(
            f"| two hosts, lockstep step, {form} ({runs} runs of {_num(lock.get('duration_s'), 'g')} s) "
            f"| {_num(lock.get('step_over_two_host_ping_pong'), '.2f')}x the two-host ping-pong (runs: "
            f"{_runs(lock.get('ratio_by_run') or [], '.2f')}; steps "
            f"{_runs(lock.get('step_time_us_by_run') or [], '.0f')} us{_failures(lock.get('failures'), runs)}) "
            "| two-host ping-pong before each run: "
            f"{_runs(lock.get('ping_pong_us_by_run') or [], '.0f')} us "
            f"| <= 1.5x: {_goal(lock.get('goal_met'))} |"
        )
    rows.append(
        f"| two hosts, realtime 1 kHz ({_num(rt.get('duration_s'), 'g')} s, `sim.command_timeout` "
        f"{_num(rt.get('command_timeout_ms'), 'g')} ms) | command age p50 / p99 / max "
        f"{_num(rt.get('command_age_p50_ms'), '.0f')} / {_num(rt.get('command_age_p99_ms'), '.0f')} / "
        f"{_num(rt.get('command_age_max_ms'), '.0f')} ms; passive steps {rt.get('fallback_steps')} of "
        f"{_num(rt.get('ticks'), '.0f')}{_failures([rt['failed']] if rt.get('failed') else [], 1)} | | |"
    )
    return rows


def _at_least(value: Any, bound: float) -> bool | None:
    return None if not isinstance(value, (int, float)) else value >= bound


def _at_most(value: Any, bound: float) -> bool | None:
    return None if not isinstance(value, (int, float)) else value <= bound


def section_rows(results: Mapping[str, Any]) -> list[str]:
    """One table row per headline figure of each section that ran."""
    sections = results.get("sections", {})
    rows = []
    offline = sections.get("offline")
    if offline:
        composite = _g(offline, "controllers", "composite") or {}
        rows.append(
            f"| offline closed loop, composite, 1 kHz | {_num(composite.get('realtime_factor'), '.1f')}x real time | "
            f"bare plant RK4 step {_num(offline.get('bare_plant_realtime_factor'), '.0f')}x real time | >= 50x: "
            f"{_goal(offline.get('goal_met'))} |"
        )
    bag = sections.get("bag")
    if bag:
        speedup = _g(bag, "load_speedup_vs_rosbags")
        rows.append(
            f"| bag loading (`load_bag`, CRCs checked) | {_num(speedup, '.1f')}x rosbags | "
            f"rosbags `AnyReader` + `deserialize` | >= 10x: {_goal(_at_least(speedup, 10))} |"
        )
    graph = sections.get("graph")
    if graph:
        rows += graph_rows(graph) + stall_probed_row(graph)
    recorder = sections.get("recorder")
    if recorder:
        sustained = _g(recorder, "live", "max_lossless_msgs_per_s")
        margin = recorder.get("max_lossless_over_realtime_demand")
        rows.append(
            f"| recorder, sustained with no message lost | {_num(sustained, '.0f')} "
            f"msgs/s ({_num(margin, '.1f')}x what the realtime graph needs) | "
            f"`BagWriter` alone {_num(_g(recorder, 'offline_bag_writer', 'msgs_per_s'), '.0f')} msgs/s | none lost at "
            f"every level: {_goal(_g(recorder, 'live', 'all_lossless'))} |"
        )
    two_hosts = sections.get("two_hosts")
    if two_hosts and "skipped" not in two_hosts:
        rows += two_host_rows(two_hosts)
    sweep = sections.get("sweep")
    if sweep:
        engine, dask, memory = sweep.get("batch_engine", {}), sweep.get("dask", {}), sweep.get("memory", {})
        rows.append(
            f"| sweep batch engine | {_num(engine.get('batch_kernel_aggregate_realtime_factor'), '.0f')}x real time "
            f"in aggregate | scalar loop {_num(engine.get('scalar_loop_realtime_factor'), '.0f')}x | >= 5000x: "
            f"{_goal(engine.get('goal_met'))} |"
        )
        rows.append(
            f"| sweep on 2 local Dask workers | {_num(100 * (dask.get('parallel_efficiency') or 0), '.0f')} % parallel "
            f"efficiency (median of {len(dask.get('efficiency_by_round') or [])} alternating rounds: "
            f"{_runs([100 * r for r in dask.get('efficiency_by_round') or []], '.0f')} %; the tasks ran "
            f"{_num(dask.get('two_at_once_slowdown'), '.2f')}x as long in the workers, with "
            f"{_num(dask.get('page_faults_per_task_in_workers'), '.0f')} page faults per task against "
            f"{_num(dask.get('page_faults_per_task_in_process'), '.0f')}; Dask's own share of the wall time "
            f"{_num(100 * (dask.get('dask_share_of_wall') or 0), '.0f')} %) "
            f"| in-process batch by round: {_runs(dask.get('in_process_s_by_round') or [], '.1f')} s "
            f"| >= 80 %: {_goal(dask.get('goal_met'))} |"
        )
        rows.append(
            f"| sweep of {memory.get('scenarios', 'n/a')} scenarios, streamed | "
            f"{_num(memory.get('peak_rss_mb'), '.0f')} MB peak RSS | | < 2 GB: {_goal(memory.get('goal_met'))} |"
        )
    return rows


def block(results: Mapping[str, Any], measured_at: str) -> str:
    machine = results.get("machine", {})
    head = (
        f"`make bench` at commit {measured_at}, {machine.get('date_utc', '')} UTC: {machine.get('cpus', '?')} CPUs, "
        f"{machine.get('platform', '')}, Python {machine.get('python', '')}; load average "
        f"{_num(machine.get('load_before'), '.1f')} before the run and {_num(machine.get('load_after'), '.1f')} "
        "after it."
    )
    table = ["| figure | value | baseline in the same run | goal |", "|---|---|---|---|", *section_rows(results)]
    return "\n".join([head, "", *table])


def readme_line(results: Mapping[str, Any], measured_at: str) -> str:
    graph = _g(results, "sections", "graph") or {}
    lock = _g(graph, "lockstep", "separate") or {}
    rt = _g(graph, "realtime", "separate_alone") or {}
    composed = _g(graph, "realtime", "composed_alone") or {}
    return (
        f"Speed (`make bench` at {measured_at}, [performance](doc/performance.md)): a lockstep step takes "
        f"{_num(lock.get('ratio_median'), '.2f')}x a bare two-process ping-pong and "
        f"{_num(lock.get('cpu_us_per_step_median'), '.0f')} us of CPU; the realtime graph at 1 kHz, "
        f"recorded, uses {_num(rt.get('cores'), '.2f')} cores ({_num(composed.get('cores'), '.2f')} composed in one "
        f"process) with a p99 period error of {_num(rt.get('period_error_p99_ms'), '.3f')} ms."
    )


def replace_between(path: Path, begin: str, end: str, text: str) -> bool:
    """Replace what stands between ``begin`` and ``end`` in ``path``; False if the markers are missing."""
    if not path.is_file():
        return False
    page = path.read_text(encoding="utf-8")
    if page.count(begin) != 1 or page.count(end) != 1 or page.index(begin) > page.index(end):
        return False
    head, rest = page.split(begin, 1)
    tail = rest.split(end, 1)[1]
    path.write_text(f"{head}{begin}\n{text}\n{end}{tail}", encoding="utf-8")
    return True
