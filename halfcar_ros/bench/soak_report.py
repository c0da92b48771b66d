"""The soak's verdicts: messages published against the bag, memory growth, deadlines; its tables and figure.

Every figure comes from the run's own files (``summary.json``, the bag, the memory samples), and
every goal is one verdict line: ``ok``, ``FAIL`` (exit 1) or ``warn`` (reported, not a goal).
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from halfcar_ros.bench.soak_memory import ProcTrack, growth

#: Node name -> the /halfcar topics its msgs_out counts (where a summary has no ``published``).
PUBLISHES: dict[str, tuple[str, ...]] = {
    "plant_simulator": ("/halfcar/state",),
    "controller": ("/halfcar/command", "/halfcar/controller_state"),
    "road_profile": ("/halfcar/road",),
    "power_monitor": ("/halfcar/power",),
}
NODE_NAMES = (*PUBLISHES, "recorder")
STATE_TOPIC = "/halfcar/state"
TIMING_KEYS = (
    "deadline_misses", "deadline_miss_fraction", "ticks", "period_error_p50_ms", "period_error_p99_ms",
    "period_error_max_ms", "command_age_p50_ms", "command_age_p99_ms", "command_age_max_ms",
    "fallback_steps", "road_holds", "states_skipped", "rejected", "rejected_by_reason",
)  # fmt: skip


def published_per_topic(nodes: Mapping[str, Mapping[str, Any]]) -> dict[str, int]:
    """Messages each /halfcar topic's publisher sent, from the node summaries."""
    out: dict[str, int] = {}
    for name, topics in PUBLISHES.items():
        summary = nodes.get(name) or {}
        reported = summary.get("published")
        if isinstance(reported, Mapping):
            for topic, count in reported.items():
                out[str(topic)] = out.get(str(topic), 0) + int(count)
            continue
        total = int(summary.get("msgs_out", 0) or 0)
        for topic in topics:
            out[topic] = out.get(topic, 0) + total // len(topics)
    return out


def bag_counts(bag: Path) -> dict[str, int]:
    """Messages per topic in the bag, counted by streaming its MCAP file(s)."""
    from halfcar_ros.bag.stream import iter_raw_messages

    counts: dict[str, int] = {}
    for topic, _t, _blob in iter_raw_messages(bag):
        counts[topic] = counts.get(topic, 0) + 1
    return counts


def compare(published: Mapping[str, int], recorded: Mapping[str, int]) -> list[dict[str, Any]]:
    rows = []
    for topic in sorted(published):
        got = int(recorded.get(topic, 0))
        rows.append({"topic": topic, "published": published[topic], "in_bag": got, "lost": published[topic] - got})
    return rows


def run_summary(run_dir: Path) -> dict[str, Any]:
    """``run_graph``'s ``summary.json`` of the run ({} where it wrote none)."""
    for path in (run_dir / "logs" / "summary.json", run_dir / "summary.json"):
        if path.is_file():
            loaded: dict[str, Any] = json.loads(path.read_text("utf-8"))
            return loaded
    return {}


def message_verdict(run_dir: Path, nodes: Mapping[str, Any]) -> tuple[bool, str, list[dict[str, Any]], int]:
    """(ok, verdict, per-topic rows, messages lost): the node summaries' counts against the bag's."""
    published = published_per_topic(nodes)
    try:
        recorded = bag_counts(run_dir)
    except Exception as exc:  # a bag that cannot be read is a finding, reported as such
        return False, f"FAIL messages: bag unreadable ({type(exc).__name__}: {exc})", compare(published, {}), 0
    rows = compare(published, recorded)
    lost = sum(max(0, r["lost"]) for r in rows)
    if lost or not rows:
        per_topic = ", ".join(f"{r['topic']} {r['lost']}" for r in rows)
        return False, f"FAIL messages: {lost} lost ({per_topic})", rows, lost
    total = sum(r["published"] for r in rows)
    return True, f"ok   messages: none lost ({total} published on {len(rows)} topics)", rows, lost


def between_nodes(nodes: Mapping[str, Any]) -> list[dict[str, Any]]:
    """What each graph subscriber of the states received of what the plant published (information)."""
    sent = published_per_topic(nodes).get(STATE_TOPIC)
    out = []
    for reader in ("power_monitor", "controller"):
        got = nodes.get(reader, {}).get("msgs_in")
        if isinstance(got, int) and isinstance(sent, int):
            out.append(
                {"link": f"{reader} <- {STATE_TOPIC}", "received": got, "published": sent, "missing": sent - got}
            )
    return out


def memory_verdict(
    tracks: Iterable[ProcTrack], start: float, end: float, max_growth_pct: float, max_growth_mb: float
) -> tuple[bool, str, dict[str, Any]]:
    """(ok, verdict, per-process growth): every node's RSS growth over [start, end] below its limit."""
    memory: dict[str, Any] = {}
    for track in tracks:
        key = track.name if track.name not in memory else f"{track.name}[{track.pid}]"
        memory[key] = {
            "pid": track.pid,
            **growth(track, start, end),
            "series": [[s.t, round(s.rss_kb / 1024, 2)] for s in track.samples],
        }
    worst: list[str] = []
    for name, entry in memory.items():
        if entry["growth_mb"] is None:
            if name.split("[")[0] in NODE_NAMES:
                worst.append(f"{name}: too few samples after the warm-up")
            continue
        limit_mb = max(entry["baseline_mb"] * max_growth_pct / 100.0, max_growth_mb)
        entry["limit_mb"] = round(limit_mb, 2)
        entry["ok"] = entry["growth_mb"] < limit_mb
        if not entry["ok"]:
            worst.append(f"{name} +{entry['growth_mb']} MB ({entry['growth_pct']} %)")
    if worst:
        return False, f"FAIL memory: {'; '.join(worst)}", memory
    grown = max((e["growth_pct"] for e in memory.values() if e.get("growth_pct") is not None), default=0.0)
    return True, f"ok   memory: largest growth {grown:.2f} %", memory


def deadline_verdict(
    timing: Mapping[str, Any], stalls: Any, max_miss_fraction: float, strict: bool
) -> tuple[bool, str]:
    """(ok, verdict): the plant's miss fraction against the goal, the stall probe's attribution beside it."""
    miss = timing.get("plant_simulator", {}).get("deadline_miss_fraction")
    met = miss is not None and miss <= max_miss_fraction
    attributed = ""
    outside = stalls.get("deadline_miss_fraction_outside_machine_stalls") if isinstance(stalls, dict) else None
    if isinstance(stalls, dict) and isinstance(outside, float):
        attributed = (
            f"; {stalls['misses_in_machine_stalls']} of its {stalls.get('misses')} misses during machine stalls, "
            f"{outside:.3g} outside them (stall probe)"
        )
    word = "ok  " if met else ("FAIL" if strict else "warn")
    shown = miss if miss is not None else "n/a"
    return (
        met or not strict,
        f"{word} deadlines: plant miss fraction {shown} (goal <= {max_miss_fraction:g}){attributed}",
    )


def evaluate(
    *,
    run_dir: Path,
    run_graph_code: int | None,
    tracks: Iterable[ProcTrack],
    all_up_at: float | None,
    last_up_at: float | None,
    warmup: float,
    started: float,
    args: argparse.Namespace,
    duration: float,
    wall: float,
) -> dict[str, Any]:
    """The soak report (dict) and its verdicts.  Sample times are seconds since ``started``
    (``time.monotonic``, the clock of the plant's ``loop_perf_from``); the memory baseline is taken
    ``warmup`` s after the plant's first step (a slow machine may still be starting the nodes for
    seconds after every process is up), or after all processes were up if the plant never stepped."""
    summary = run_summary(run_dir)
    nodes: dict[str, Any] = summary.get("nodes", {})
    run_info: dict[str, Any] = summary.get("run", {})
    verdicts: list[str] = []
    ok = run_graph_code == 0
    if not ok:
        verdicts.append(f"FAIL run: run_graph exited with {run_graph_code}: {run_info.get('error')}")
    messages_ok, text, rows, lost = message_verdict(run_dir, nodes)
    verdicts.append(text)
    first_due = nodes.get("plant_simulator", {}).get("loop_perf_from")
    loop_at = float(first_due) - started if isinstance(first_due, (int, float)) and math.isfinite(first_due) else None
    start = max(all_up_at or 0.0, loop_at or 0.0) + warmup
    # the last samples while the run was still going, before the nodes' shutdown
    end = last_up_at - max(2.0 * args.sample_period, 2.0) if last_up_at is not None else float("inf")
    memory_ok, text, memory = memory_verdict(tracks, start, end, args.max_growth_pct, args.max_growth_mb)
    verdicts.append(text + (f" after {warmup:g} s of warm-up from the plant's first step" if memory_ok else ""))
    timing = {name: {k: nodes.get(name, {})[k] for k in TIMING_KEYS if k in nodes.get(name, {})}
              for name in ("plant_simulator", "controller")}  # fmt: skip
    stalls = summary.get("machine_stalls")
    deadlines_ok, text = deadline_verdict(timing, stalls, args.max_miss_fraction, args.strict_deadlines)
    verdicts.append(text)
    recorder = nodes.get("recorder", {})
    return {
        "ok": ok and messages_ok and memory_ok and deadlines_ok,
        "verdicts": verdicts,
        "duration_s": duration,
        "hogs": args.hogs,
        "wall_time_s": round(wall, 2),
        "warmup_s": warmup,
        "all_nodes_up_at_s": all_up_at,
        "plant_loop_from_s": loop_at,
        "memory_baseline_from_s": start,
        "run_graph_exit_code": run_graph_code,
        "run": run_info,
        "messages": rows,
        "messages_lost": lost,
        "between_nodes": between_nodes(nodes),
        "recorder": {k: recorder.get(k) for k in ("messages_recorded", "messages_by_topic", "drained_at_close")},
        "memory": memory,
        "timing": timing,
        "machine_stalls": stalls,
        "goals": {
            "max_growth_pct": args.max_growth_pct,
            "max_growth_mb": args.max_growth_mb,
            "max_miss_fraction": args.max_miss_fraction,
            "strict_deadlines": args.strict_deadlines,
        },
    }


def markdown(report: Mapping[str, Any]) -> str:
    """``soak.md``: the verdicts, then the messages, memory and timing tables."""
    lines = [
        f"# Soak: {report['duration_s']:g} s realtime, {report.get('hogs', 0)} CPU hogs beside it "
        f"({'PASS' if report['ok'] else 'FAIL'})",
        "",
        *[f"- {v}" for v in report["verdicts"]],
        "",
        "## Messages (published by the nodes vs. in the bag)",
        "",
        "| topic | published | in bag | lost |",
        "|---|---:|---:|---:|",
        *[f"| {r['topic']} | {r['published']} | {r['in_bag']} | {r['lost']} |" for r in report["messages"]],
        "",
        "Between the nodes (information, not a goal: the realtime controller uses the newest state only):",
        "",
        *[
            f"- {b['link']}: {b['received']} of {b['published']} ({b['missing']} missing)"
            for b in report["between_nodes"]
        ],
        "",
        f"## Memory (RSS; baseline at {report['memory_baseline_from_s']:.1f} s, {report['warmup_s']:g} s after the "
        "plant's first step; figure: soak.png)",
        "",
        "| process | samples | baseline MB | final MB | peak MB | growth MB | growth % | limit MB |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, e in report["memory"].items():
        lines.append(
            f"| {name} | {e['samples']} | {e['baseline_mb']} | {e['final_mb']} | {e.get('peak_mb')} | "
            f"{e['growth_mb']} | {e['growth_pct']} | {e.get('limit_mb', '')} |"
        )
    lines += ["", "## Timing", "", "| node | metric | value |", "|---|---|---:|"]
    for node, entries in report["timing"].items():
        for key, value in entries.items():
            shown = f"{value:.6g}" if isinstance(value, float) else str(value)
            lines.append(f"| {node} | {key} | {shown} |")
    return "\n".join(lines) + "\n"


def figure(report: Mapping[str, Any], path: Path) -> None:
    """``soak.png``: every process's RSS over the soak, the warm-up shaded (where memory is not judged)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    for name, entry in sorted(report["memory"].items()):
        series = entry["series"]
        if series:
            ax.plot([t for t, _ in series], [mb for _, mb in series], label=name, lw=1.2)
    ax.axvspan(0.0, float(report["memory_baseline_from_s"]), color="0.9", label="start-up and warm-up")
    ax.set_xlabel("time since the soak started [s]")
    ax.set_ylabel("resident memory [MB]")
    ax.set_title(f"Soak: {report['duration_s']:g} s realtime, {report.get('hogs', 0)} CPU hogs, "
                 f"{report['messages_lost']} messages lost")  # fmt: skip
    ax.legend(fontsize=8, loc="center right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
