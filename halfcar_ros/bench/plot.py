"""The bench's graph figures as one picture: CPU per step, step over ping-pong, realtime cores and misses.

    python -m halfcar_ros.bench.plot bench/results.json [--out bench/bench.png]

``make bench`` draws it as ``bench/bench.png`` from the run's results, and after a whole run as
doc/figures/bench.png too, beside the figures block of doc/performance.md.  Every run is a dot,
every goal a dashed line, so a run that strays from the others is seen at once.  A section that
did not run leaves its panels saying so.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from halfcar_ros.bench.graph import FORMS, GOALS

#: Lockstep configurations: (the key in the graph section's ``lockstep``, the label).
LOCKSTEP = tuple((f"{form}{rec}", f"{form}{' recorded' if rec else ''}") for form in FORMS for rec in ("", "_recorded"))
#: Realtime configurations: (the key in the graph section's ``realtime``, the label).
REALTIME = tuple((f"{form}_{load}", f"{form}\n{text}") for load, text in (("alone", "alone"), ("two_hogs", "2 hogs"))
                 for form in FORMS)  # fmt: skip
TWO_HOST_RATIO_MAX = 1.5


def _get(value: Any, *keys: str) -> Any:
    for key in keys:
        if not isinstance(value, Mapping):
            return None
        value = value.get(key)
    return value


def _numbers(values: Any) -> list[float]:
    return [float(v) for v in values or [] if isinstance(v, (int, float))]


def _nothing(ax: Any, title: str) -> None:
    ax.set_title(title)
    ax.text(0.5, 0.5, "not measured in this run", ha="center", va="center", transform=ax.transAxes)
    ax.set_xticks([])
    ax.set_yticks([])


def lockstep_cpu(ax: Any, graph: Mapping[str, Any] | None) -> None:
    """Stacked CPU per step by process, each configuration; the ping-pong's CPU per round trip; the goal."""
    title = "lockstep: CPU per step, all processes"
    configs = [(key, label) for key, label in LOCKSTEP if _get(graph, "lockstep", key)]
    if not configs:
        _nothing(ax, title)
        return
    names = sorted({n for key, _ in configs for n in _get(graph, "lockstep", key, "cpu_us_per_step_by_process") or {}})
    for i, (key, _) in enumerate(configs):
        left = 0.0
        by_process = _get(graph, "lockstep", key, "cpu_us_per_step_by_process") or {}
        for j, name in enumerate(names):
            width = float(by_process.get(name, 0.0))
            ax.barh(i, width, left=left, color=f"C{j}", label=name if i == 0 else None)
            left += width
        pong = _get(graph, "lockstep", key, "ping_pong_cpu_us_per_round_trip_median")
        if isinstance(pong, (int, float)):
            ax.plot([pong], [i], "k|", markersize=18, label="ping-pong round trip" if i == 0 else None)
    ax.axvline(GOALS["lockstep_cpu_us_per_step_max"], color="k", linestyle="--", linewidth=1, label="goal (unrecorded)")
    ax.set_yticks(range(len(configs)), [label for _, label in configs])
    ax.invert_yaxis()
    ax.set_xlabel("us of CPU per step")
    ax.set_title(title)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=4, frameon=False)


def lockstep_ratio(ax: Any, graph: Mapping[str, Any] | None, two_hosts: Mapping[str, Any] | None) -> None:
    """Every lockstep run's step over the ping-pong right before it, one host and two; the goals."""
    title = "lockstep: step over the ping-pong, every run"
    rows: list[tuple[str, list[float], float]] = []
    for key, label in LOCKSTEP:
        runs = _get(graph, "lockstep", key, "runs") or []
        ratios = _numbers(r.get("ratio") for r in runs)
        if ratios:
            goal = GOALS["lockstep_over_ping_pong_max"] if not key.endswith("_recorded") else float("nan")
            rows.append((label, ratios, goal))
    for key, label in (("lockstep", "two hosts\nseparate"), ("lockstep_composed", "two hosts\nrig composed")):
        ratios = _numbers(_get(two_hosts, key, "ratio_by_run"))
        if ratios:
            rows.append((label, ratios, TWO_HOST_RATIO_MAX))
    if not rows:
        _nothing(ax, title)
        return
    for i, (_, ratios, goal) in enumerate(rows):
        ax.plot(ratios, [i] * len(ratios), "o", color="C0", alpha=0.7)
        if goal == goal:  # not NaN: this row has a goal
            ax.plot([goal, goal], [i - 0.4, i + 0.4], "k--", linewidth=1)
    ax.set_yticks(range(len(rows)), [label for label, _, _ in rows])
    ax.invert_yaxis()
    ax.set_xlabel("step / ping-pong round trip (dashed: the goal)")
    ax.set_title(title)


def realtime_cores(ax: Any, graph: Mapping[str, Any] | None) -> None:
    """Every realtime run's cores, each form alone and beside two hogs; the goal."""
    title = "realtime 1 kHz, recorded: cores used, every run"
    rows = [(label, _numbers(_get(graph, "realtime", key, "cores_by_run"))) for key, label in REALTIME]
    rows = [(label, cores) for label, cores in rows if cores]
    if not rows:
        _nothing(ax, title)
        return
    for i, (_, cores) in enumerate(rows):
        ax.plot([i] * len(cores), cores, "o", color="C1", alpha=0.7)
    ax.axhline(GOALS["realtime_cores_max"], color="k", linestyle="--", linewidth=1)
    ax.set_xticks(range(len(rows)), [label for label, _ in rows])
    ax.set_ylim(bottom=0)
    ax.set_ylabel("cores (dashed: the goal)")
    ax.set_title(title)


def realtime_misses(ax: Any, graph: Mapping[str, Any] | None) -> None:
    """Every realtime run's deadline misses (%), and the probed runs' misses outside the machine's stalls."""
    title = "realtime 1 kHz: deadline misses, every run"
    rows = [(label, _numbers(_get(graph, "realtime", key, "deadline_miss_fraction_by_run"))) for key, label in REALTIME]
    probed = _get(graph, "realtime", "stall_probed", "runs") or []
    rows.append(("separate\nprobed", _numbers(r.get("deadline_miss_fraction") for r in probed)))
    outside = _numbers(r.get("deadline_miss_fraction_outside_machine_stalls") for r in probed)
    rows = [(label, values) for label, values in rows if values]
    if not rows:
        _nothing(ax, title)
        return
    floor = 1e-4  # 0.0001 %: a run with no miss is drawn on the floor
    for i, (_, values) in enumerate(rows):
        ax.plot([i] * len(values), [max(100 * v, floor) for v in values], "o", color="C3", alpha=0.7)
    if outside:
        i = len(rows) - 1
        ax.plot([i] * len(outside), [max(100 * v, floor) for v in outside], "x", color="k",
                label="outside the machine's stalls")  # fmt: skip
        ax.legend(fontsize=7, loc="upper left")
    ax.axhline(100 * GOALS["realtime_miss_fraction_max"], color="k", linestyle="--", linewidth=1)
    ax.set_yscale("log")
    ax.set_xticks(range(len(rows)), [label for label, _ in rows])
    ax.set_ylabel(f"% of ticks missed (dashed: the goal; none: {floor:g})")
    ax.set_title(title)


def draw(results: Mapping[str, Any], path: Path, measured_at: str = "") -> Path:
    """The four panels of ``results`` (``make bench``'s results.json) into ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sections = results.get("sections") or {}
    graph = sections.get("graph") if "error" not in (sections.get("graph") or {"error": 1}) else None
    two_hosts = sections.get("two_hosts") if "lockstep" in (sections.get("two_hosts") or {}) else None
    fig, axes = plt.subplots(2, 2, figsize=(13, 8.5))
    lockstep_cpu(axes[0][0], graph)
    lockstep_ratio(axes[0][1], graph, two_hosts)
    realtime_cores(axes[1][0], graph)
    realtime_misses(axes[1][1], graph)
    machine = results.get("machine") or {}
    bare = _get(sections, "offline", "bare_plant_realtime_factor")
    speed = f"; a bare plant step {bare:.0f}x real time" if isinstance(bare, (int, float)) else ""
    measured_at = measured_at or str(machine.get("commit") or "")
    at = f" at {measured_at}" if measured_at else ""
    fig.suptitle(f"make bench{at}, {machine.get('date_utc', '')} UTC, {machine.get('cpus', '?')} CPUs{speed}")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m halfcar_ros.bench.plot", description=__doc__.splitlines()[0])
    parser.add_argument("results", help="make bench's results.json")
    parser.add_argument("--out", default=None, help="the PNG (default: bench.png beside the results)")
    args = parser.parse_args(argv)
    source = Path(args.results)
    try:
        results = json.loads(source.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        print(f"plot: error: {source}: cannot read the results ({exc})", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else source.with_name("bench.png")
    print(draw(results, out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
