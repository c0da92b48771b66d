"""Soak test: the node graph in realtime for minutes, recorded; nothing lost, memory flat, deadlines.

    python scripts/soak.py --minutes 10 --out runs/soak

Runs ``run_graph --mode realtime --record`` (every node its own process, as ``ros2 run`` starts
it, at ``sim.rate_hz``, default 1 kHz) for the given time and, meanwhile, samples every few
seconds the resident memory (``VmRSS`` of ``/proc/<pid>/status``) of every process of the run
(run_graph itself and each node it started).  Afterwards it compares

* **messages published per topic** (the node summaries: ``published`` when the nodes report it,
  else derived from ``msgs_out``: plant -> state, controller -> command and controller_state (half
  each), road_profile -> road, power_monitor -> power) against **messages in the bag** (counted by
  streaming the MCAP file, an independent count from the recorder's own);
* **memory growth** of every process from its first sample after the warm-up (default: the first
  minute, at most a quarter of the run) to its last sample while the run was still going;
* **deadline misses** (plant and controller wall-clock loops), period error, command age and the
  passive-fallback steps of the plant.

Goals (exit code 1 when one is missed, 0 when all are met; 2 on bad arguments):
no message lost on any topic; memory growth of every node process below ``--max-growth-pct``
(default 10 %) of its post-warm-up size -- or, if ``--max-growth-mb`` is given, below that many
MB, whichever is larger (a short soak's few MB of allocator noise are not a leak); the run
itself succeeded.  Deadline misses are reported against ``--max-miss-fraction`` (default 0.001)
but only fail the soak with ``--strict-deadlines`` (they measure the machine as much as the code).

Writes ``soak.json`` (everything, with the memory time series) and ``soak.md`` (tables) into
``--out``; the run itself (bag + logs) goes to ``--out/run``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from halfcar_ros.bench.hogs import Hogs
from halfcar_ros.cli.common import OneLineParser, UsageError, run_main

#: Node name -> the /halfcar topics its msgs_out counts (the fallback when no 'published' is reported).
PUBLISHES: dict[str, tuple[str, ...]] = {
    "plant_simulator": ("/halfcar/state",),
    "controller": ("/halfcar/command", "/halfcar/controller_state"),
    "road_profile": ("/halfcar/road",),
    "power_monitor": ("/halfcar/power",),
}
NODE_NAMES = (*PUBLISHES, "recorder")
STATE_TOPIC = "/halfcar/state"


@dataclass
class Sample:
    t: float  # s since the soak started
    rss_kb: int


@dataclass
class ProcTrack:
    """Memory samples of one process of the run."""

    pid: int
    name: str
    samples: list[Sample] = field(default_factory=list)


def read_rss_kb(pid: int) -> int | None:
    """``VmRSS`` of ``/proc/<pid>/status`` in kB (None if the process is gone)."""
    try:
        with open(f"/proc/{pid}/status", encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        return None
    return None


def _ppid(pid: int) -> int | None:
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    try:
        return int(text.rsplit(")", 1)[1].split()[1])
    except (IndexError, ValueError):
        return None


def _name(pid: int) -> str:
    """The halfcar_ros executable a process runs (``.../lib/halfcar_ros/<exe>`` in its command line)."""
    try:
        args = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return f"pid{pid}"
    for arg in args:
        text = arg.decode("utf-8", "replace")
        if "/lib/halfcar_ros/" in text:
            return text.rsplit("/", 1)[-1]
    return Path(args[0].decode("utf-8", "replace")).name if args and args[0] else f"pid{pid}"


def descendants(root: int) -> list[int]:
    """``root`` and every process below it (from the parent pids in ``/proc``)."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            parent = _ppid(int(entry))
            if parent is not None:
                children.setdefault(parent, []).append(int(entry))
    out, todo = [], [root]
    while todo:
        pid = todo.pop()
        out.append(pid)
        todo.extend(children.get(pid, ()))
    return out


def growth(track: ProcTrack, warmup_s: float, end_s: float) -> dict[str, Any]:
    """Memory growth of one process from its first sample at t >= warmup_s to its last at t <= end_s."""
    window = [s for s in track.samples if warmup_s <= s.t <= end_s]
    if len(window) < 2:
        return {"samples": len(window), "baseline_mb": None, "final_mb": None, "growth_mb": None, "growth_pct": None}
    base, last = window[0].rss_kb, window[-1].rss_kb
    return {
        "samples": len(window),
        "baseline_mb": round(base / 1024, 2),
        "final_mb": round(last / 1024, 2),
        "peak_mb": round(max(s.rss_kb for s in window) / 1024, 2),
        "growth_mb": round((last - base) / 1024, 2),
        "growth_pct": round(100.0 * (last - base) / base, 2) if base else None,
    }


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


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="soak", description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, default=10.0, help="run length [min] (default 10)")
    parser.add_argument("--seconds", type=float, help="run length [s] (overrides --minutes)")
    parser.add_argument("--params", default=None, help="params file (default: config/halfcar.yaml of the package)")
    parser.add_argument("--controller", default="composite", help="controller.algorithm (default composite)")
    parser.add_argument("--out", required=True, help="output folder (must not exist)")
    parser.add_argument("--domain-id", type=int, default=120, help="ROS_DOMAIN_ID of the run (default 120)")
    parser.add_argument("--sample-period", type=float, default=2.0, help="memory sampling period [s] (default 2)")
    parser.add_argument("--warmup", type=float, help="memory baseline after this long [s] (default min(60, T/4))")
    parser.add_argument("--max-growth-pct", type=float, default=10.0, help="memory goal [%%] (default 10)")
    parser.add_argument("--max-growth-mb", type=float, default=0.0, help="alternative absolute memory goal [MB]")
    parser.add_argument("--max-miss-fraction", type=float, default=0.001, help="deadline-miss goal (default 0.001)")
    parser.add_argument("--strict-deadlines", action="store_true", help="fail the soak on the deadline goal too")
    parser.add_argument(
        "--stall-probe",
        action="store_true",
        help="run_graph --stall-probe: say how many deadline misses fell in machine stalls (the goal stays on all)",
    )
    parser.add_argument(
        "--hogs", type=int, default=0, help="CPU hogs (normal-priority busy loops) beside the run, e.g. 2: one per core"
    )
    parser.add_argument("--run-graph", default=None, help="run_graph executable (default: the installed one)")
    parser.add_argument("-p", "--param", action="append", default=[], help="extra NAME:=VALUE for run_graph")
    parser.add_argument("--quiet", action="store_true")
    return parser


def _default_params() -> Path:
    candidate = Path(__file__).resolve().parent.parent / "config" / "halfcar.yaml"
    if candidate.is_file():
        return candidate
    try:
        from ament_index_python.packages import get_package_share_directory

        shared = Path(get_package_share_directory("halfcar_ros")) / "config" / "halfcar.yaml"
    except Exception:  # not installed with colcon
        shared = candidate
    if shared.is_file():
        return shared
    raise UsageError("no --params given and config/halfcar.yaml not found")


def run(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    duration = float(args.seconds) if args.seconds is not None else 60.0 * float(args.minutes)
    if not duration > 0:
        raise UsageError(f"--seconds/--minutes: got {duration:g} s; allowed: a positive duration")
    if not args.sample_period > 0:
        raise UsageError(f"--sample-period {args.sample_period:g}: allowed: > 0")
    warmup = float(args.warmup) if args.warmup is not None else min(60.0, duration / 4)
    out = Path(args.out)
    if out.exists():
        raise UsageError(f"--out {out}: already exists; choose a new folder")
    params = Path(args.params) if args.params else _default_params()
    if args.run_graph:
        run_graph = [args.run_graph]
    else:
        from halfcar_ros.graph.processes import executable

        run_graph = [str(executable("run_graph"))]
    try:
        out.mkdir(parents=True)
    except OSError as exc:
        raise UsageError(f"--out {out}: cannot create the folder ({exc.strerror})") from None
    run_dir = out / "run"
    command = [
        *run_graph,
        "--params", str(params), "--controller", args.controller, "--mode", "realtime",
        "--duration", repr(duration), "--out", str(run_dir), "--record", "--domain-id", str(args.domain_id),
        "--quiet", "--timeout", repr(duration + 180.0), *(["--stall-probe"] if args.stall_probe else []),
    ]  # fmt: skip
    for item in args.param:
        command += ["-p", item]

    def say(text: str) -> None:
        if not args.quiet:
            print(f"[soak] {text}", file=sys.stderr, flush=True)

    if args.hogs < 0:
        raise UsageError(f"--hogs {args.hogs}: allowed: an integer >= 0")
    say(
        f"{duration:g} s realtime, controller {args.controller}, domain {args.domain_id}, "
        f"{args.hogs} CPU hogs, out {out}"
    )
    hogs = Hogs(args.hogs)
    hogs.start()
    started = time.monotonic()
    log = (out / "run_graph.log").open("wb")
    proc = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT)
    tracks: dict[int, ProcTrack] = {}
    all_up_at: float | None = None
    last_up_at: float | None = None
    next_sample = started
    next_note = started + 30.0
    try:
        while proc.poll() is None:
            now = time.monotonic()
            if now >= next_sample:
                next_sample += args.sample_period
                t = now - started
                alive_nodes = set()
                for pid in descendants(proc.pid):
                    rss = read_rss_kb(pid)
                    if rss is None:
                        continue
                    track = tracks.get(pid)
                    if track is None:
                        track = tracks[pid] = ProcTrack(pid, _name(pid) if pid != proc.pid else "run_graph")
                    track.samples.append(Sample(round(t, 3), rss))
                    alive_nodes.add(track.name)
                if all(name in alive_nodes for name in NODE_NAMES):
                    if all_up_at is None:
                        all_up_at = t
                        say(f"all {len(NODE_NAMES)} nodes up after {t:.1f} s")
                    last_up_at = t
            if now >= next_note:
                next_note += 60.0
                say(f"{now - started:.0f} s")
            time.sleep(min(0.2, max(0.0, next_sample - time.monotonic())))
    except KeyboardInterrupt:
        proc.send_signal(2)
        proc.wait(timeout=60)
        raise
    finally:
        log.close()
        hogs.stop()
    code = proc.returncode
    wall = time.monotonic() - started
    report = evaluate(
        run_dir=run_dir,
        run_graph_code=code,
        tracks=list(tracks.values()),
        all_up_at=all_up_at,
        last_up_at=last_up_at,
        warmup=warmup,
        args=args,
        duration=duration,
        wall=wall,
    )
    (out / "soak.json").write_text(json.dumps(report, indent=1) + "\n", encoding="utf-8")
    (out / "soak.md").write_text(markdown(report), encoding="utf-8")
    for line in report["verdicts"]:
        say(line)
    say(f"report: {out / 'soak.md'}")
    return 0 if report["ok"] else 1


def _summary(run_dir: Path) -> dict[str, Any]:
    for path in (run_dir / "logs" / "summary.json", run_dir / "summary.json"):
        if path.is_file():
            loaded: dict[str, Any] = json.loads(path.read_text("utf-8"))
            return loaded
    return {}


def evaluate(
    *,
    run_dir: Path,
    run_graph_code: int | None,
    tracks: Iterable[ProcTrack],
    all_up_at: float | None,
    last_up_at: float | None,
    warmup: float,
    args: argparse.Namespace,
    duration: float,
    wall: float,
) -> dict[str, Any]:
    """The soak report (dict) and its verdicts."""
    summary = _summary(run_dir)
    nodes: dict[str, Any] = summary.get("nodes", {})
    run_info: dict[str, Any] = summary.get("run", {})
    verdicts: list[str] = []
    ok = True
    if run_graph_code != 0:
        ok = False
        verdicts.append(f"FAIL run: run_graph exited with {run_graph_code}: {run_info.get('error')}")
    # messages
    published = published_per_topic(nodes)
    try:
        recorded = bag_counts(run_dir)
        bag_error = None
    except Exception as exc:  # a bag that cannot be read is a finding, reported as such
        recorded, bag_error = {}, f"{type(exc).__name__}: {exc}"
    rows = compare(published, recorded)
    lost = sum(max(0, r["lost"]) for r in rows)
    if bag_error is not None:
        ok = False
        verdicts.append(f"FAIL messages: bag unreadable ({bag_error})")
    elif lost or not rows:
        ok = False
        per_topic = ", ".join(f"{r['topic']} {r['lost']}" for r in rows)
        verdicts.append(f"FAIL messages: {lost} lost ({per_topic})")
    else:
        total = sum(r["published"] for r in rows)
        verdicts.append(f"ok   messages: none lost ({total} published on {len(rows)} topics)")
    recorder = nodes.get("recorder", {})
    # between the nodes (information: what each subscriber received of what was published)
    received = {
        "power_monitor <- /halfcar/state": (nodes.get("power_monitor", {}).get("msgs_in"), published.get(STATE_TOPIC)),
        "controller <- /halfcar/state": (nodes.get("controller", {}).get("msgs_in"), published.get(STATE_TOPIC)),
    }
    between = [
        {"link": link, "received": got, "published": sent, "missing": sent - got}
        for link, (got, sent) in received.items()
        if isinstance(got, int) and isinstance(sent, int)
    ]
    # memory
    memory: dict[str, Any] = {}
    start = (all_up_at or 0.0) + warmup
    # the last samples while the run was still going, before the nodes' shutdown (summary arrays)
    end = last_up_at - max(2.0 * args.sample_period, 2.0) if last_up_at is not None else float("inf")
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
        limit_mb = max(entry["baseline_mb"] * args.max_growth_pct / 100.0, args.max_growth_mb)
        entry["limit_mb"] = round(limit_mb, 2)
        entry["ok"] = entry["growth_mb"] < limit_mb
        if not entry["ok"]:
            worst.append(f"{name} +{entry['growth_mb']} MB ({entry['growth_pct']} %)")
    if worst:
        ok = False
        verdicts.append(f"FAIL memory: {'; '.join(worst)}")
    else:
        grown = max((e["growth_pct"] or 0.0 for e in memory.values() if e.get("growth_pct") is not None), default=0.0)
        verdicts.append(f"ok   memory: largest growth {grown:.2f} % after {warmup:g} s of warm-up")
    # deadlines
    timing: dict[str, Any] = {}
    for name in ("plant_simulator", "controller"):
        s = nodes.get(name, {})
        timing[name] = {
            key: s.get(key)
            for key in (
                "deadline_misses", "deadline_miss_fraction", "ticks", "period_error_p50_ms", "period_error_p99_ms",
                "period_error_max_ms", "command_age_p50_ms", "command_age_p99_ms", "command_age_max_ms",
                "fallback_steps", "road_holds", "states_skipped", "rejected", "rejected_by_reason",
            )
            if key in s
        }  # fmt: skip
    miss = timing.get("plant_simulator", {}).get("deadline_miss_fraction")
    miss_ok = miss is not None and miss <= args.max_miss_fraction
    stalls = summary.get("machine_stalls")
    attributed = ""
    outside = stalls.get("deadline_miss_fraction_outside_machine_stalls") if isinstance(stalls, dict) else None
    if isinstance(stalls, dict) and isinstance(outside, float):
        attributed = (
            f"; {stalls['misses_in_machine_stalls']} of its {stalls.get('misses')} misses during machine stalls, "
            f"{outside:.3g} outside them (stall probe)"
        )
    verdicts.append(
        f"{'ok  ' if miss_ok else ('FAIL' if args.strict_deadlines else 'warn')} deadlines: plant miss fraction "
        f"{miss if miss is not None else 'n/a'} (goal <= {args.max_miss_fraction:g}){attributed}"
    )
    if args.strict_deadlines and not miss_ok:
        ok = False
    return {
        "ok": ok,
        "verdicts": verdicts,
        "duration_s": duration,
        "hogs": args.hogs,
        "wall_time_s": round(wall, 2),
        "warmup_s": warmup,
        "all_nodes_up_at_s": all_up_at,
        "run_graph_exit_code": run_graph_code,
        "run": run_info,
        "messages": rows,
        "messages_lost": lost,
        "between_nodes": between,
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
    between = report.get("between_nodes", [])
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
        "Between the nodes (information, not a goal: realtime readers may fall behind on a loaded machine):",
        "",
        *[f"- {b['link']}: {b['received']} of {b['published']} ({b['missing']} missing)" for b in between],
        "",
        f"## Memory (RSS; baseline after {report['warmup_s']:g} s of warm-up)",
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


def main(argv: list[str] | None = None) -> None:
    run_main(run, argv)


if __name__ == "__main__":
    main()
