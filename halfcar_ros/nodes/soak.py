"""Soak run: the graph in realtime at 1 kHz with recording, checked for lost messages and memory growth.

    python -m halfcar_ros.nodes.soak --duration 600 --out runs/soak [--fifo-priority 50]

(after ``colcon build`` and ``source install/setup.bash``).  Runs ``run_graph --mode realtime
--record`` and, while it runs, samples every node process's resident memory (``VmRSS``) every
``--sample`` seconds.  Then it reports, per topic, the messages the nodes published (their
shutdown summaries) against the messages in the bag (goal: none lost), each process's memory
growth after the warm-up (goal: < 10 %), and the plant's deadline misses and fallback steps.
Writes ``<out>/soak.json`` next to the bag and exits 1 if a goal is missed.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import yaml

#: Memory growth allowed after the warm-up [fraction].
MEMORY_GROWTH_MAX = 0.10


def _children(pid: int) -> dict[int, str]:
    """Processes whose parent is ``pid``: {pid: executable name}."""
    out: dict[int, str] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            text = stat.read_text()
            ppid = int(text.rsplit(")", 1)[1].split()[1])
            if ppid != pid:
                continue
            cmd = (stat.parent / "cmdline").read_bytes().split(b"\0")
            name = Path(cmd[0].decode()).name if cmd and cmd[0] else "?"
            if name.startswith("python") and len(cmd) > 1:
                name = Path(cmd[1].decode()).name
            out[int(stat.parent.name)] = name
        except (OSError, ValueError, IndexError):
            continue
    return out


def _rss_kib(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def soak(
    duration_s: float,
    out: Path,
    domain_id: int = 85,
    fifo_priority: int = 0,
    sample_s: float = 2.0,
    warmup_s: float | None = None,
    params_file: str | None = None,
) -> dict[str, Any]:
    """Run the soak and return its report (also written to ``<out>/soak.json``)."""
    from halfcar_ros.cli.run_graph import package_lib_dir
    from halfcar_ros.nodes.bench_graph import _params_file

    warmup = warmup_s if warmup_s is not None else min(60.0, duration_s / 4)
    command = [
        str(package_lib_dir() / "run_graph"),
        "--params", params_file or _params_file(), "--mode", "realtime", "--duration", str(float(duration_s)),
        "--out", str(out), "--domain-id", str(domain_id), "--record", "--quiet",
        "--fifo-priority", str(fifo_priority),
    ]  # fmt: skip
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    started = time.monotonic()
    samples: dict[str, list[tuple[float, int]]] = {}
    while proc.poll() is None:
        now = time.monotonic() - started
        for pid, name in _children(proc.pid).items():
            rss = _rss_kib(pid)
            if rss is not None:
                samples.setdefault(name, []).append((now, rss))
        time.sleep(sample_s)
    _stdout, stderr = proc.communicate()
    report: dict[str, Any] = {"duration_s": duration_s, "run_graph_exit_code": proc.returncode}
    if proc.returncode != 0:
        report["error"] = stderr.strip()
        return report
    summary = json.loads((out / "logs" / "summary.json").read_text())
    published: dict[str, int] = {}
    for name, node in summary["nodes"].items():
        if name == "recorder":
            continue
        for topic, count in (node.get("published") or {}).items():
            published[topic] = published.get(topic, 0) + int(count)
    metadata = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    in_bag = {
        entry["topic_metadata"]["name"]: int(entry["message_count"]) for entry in metadata["topics_with_message_count"]
    }
    topics = {
        topic: {"published": n, "in_bag": in_bag.get(topic, 0), "lost": n - in_bag.get(topic, 0)}
        for topic, n in sorted(published.items())
    }
    memory: dict[str, Any] = {}
    for name, series in samples.items():
        after = [rss for t, rss in series if t >= warmup]
        if len(after) < 2:
            continue
        memory[name] = {
            "rss_after_warmup_kib": after[0],
            "rss_max_kib": max(after),
            "rss_end_kib": after[-1],
            "growth": (max(after) - after[0]) / after[0],
            "samples": len(series),
        }
    plant = summary["nodes"]["plant_simulator"]
    report.update(
        topics=topics,
        lost_total=sum(v["lost"] for v in topics.values()),
        memory=memory,
        memory_growth_max=max((m["growth"] for m in memory.values()), default=0.0),
        deadline_misses=plant.get("deadline_misses"),
        deadline_miss_fraction=plant.get("deadline_miss_fraction"),
        period_error_p99_ms=plant.get("period_error_p99_ms"),
        fallback_steps=plant.get("fallback_steps"),
        command_age_p99_ms=plant.get("command_age_p99_ms"),
        warmup_s=warmup,
    )
    report["goals_met"] = report["lost_total"] == 0 and report["memory_growth_max"] < MEMORY_GROWTH_MAX
    (out / "soak.json").write_text(json.dumps(report, indent=1) + "\n", encoding="utf-8")
    return report


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="soak", description="Realtime soak run of the node graph with recording.")
    parser.add_argument("--duration", type=float, default=600.0, help="run duration [s] (default 600)")
    parser.add_argument("--out", required=True, help="bag folder to create")
    parser.add_argument("--domain-id", type=int, default=85)
    parser.add_argument("--fifo-priority", type=int, default=0)
    parser.add_argument("--sample", type=float, default=2.0, help="memory sampling period [s]")
    args = parser.parse_args(argv)
    if Path(args.out).exists():
        print(f"soak: error: --out {args.out} already exists", file=sys.stderr)
        return 2
    report = soak(args.duration, Path(args.out), args.domain_id, args.fifo_priority, args.sample)
    print(json.dumps(report, indent=1))
    return 0 if report.get("goals_met") else 1


if __name__ == "__main__":
    raise SystemExit(main())
