"""``make bench``: every speed figure next to a baseline measured in the same run.

    python -m halfcar_ros.bench --out bench [--quick] [--only offline,bag,graph,recorder,two_hosts]

Writes ``bench/results.json``, ``bench/results.md`` and ``bench/bench.png``
(:mod:`~halfcar_ros.bench.plot`).  Figures are ratios against a baseline
run in the same process and minute (a bare plant step, rosbags' reader, the rclpy ping-pong
floor), because absolute times on shared 2-core machines move with the load; the load average at
the start and the end of every section is recorded next to it.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from halfcar_ros import __version__
from halfcar_ros.bench import figures_block, plot
from halfcar_ros.cli.common import OneLineParser
from halfcar_ros.core.params import Params, defaults
from halfcar_ros.core.plant import PlantRunner
from halfcar_ros.core.roads import make_road
from halfcar_ros.core.simulation import simulate

SECTIONS = ("offline", "bag", "graph", "recorder", "sweep", "two_hosts")
#: The repository (doc/performance.md and README.md get the figures of a whole run).
ROOT = Path(__file__).resolve().parents[2]


def load_average() -> float:
    try:
        return os.getloadavg()[0]
    except OSError:
        return float("nan")


def best_of(repeat: int, fn: Callable[[], float]) -> float:
    """The smallest of ``repeat`` timings (the least disturbed by other load)."""
    return min(fn() for _ in range(repeat))


def bench_offline(params: Params, repeat: int = 3) -> dict[str, Any]:
    """Closed-loop speed of each controller at the params' rate, against the bare plant step."""
    n = params.sim.steps
    dt = params.sim.dt
    road_rows = make_road(params).rows(n + 1, dt).tolist()

    def bare_plant() -> float:
        plant = PlantRunner(params)
        advance = plant.advance_values
        started = time.perf_counter()
        for k in range(n):
            advance(0.0, 0.0, road_rows[k])
        return time.perf_counter() - started

    plant_s = best_of(repeat, bare_plant)
    out: dict[str, Any] = {
        "rate_hz": params.sim.rate_hz,
        "steps": n,
        "bare_plant_step_us": 1e6 * plant_s / n,
        "bare_plant_realtime_factor": params.sim.duration / plant_s,
        "controllers": {},
    }
    for algorithm in ("passive", "conventional", "composite"):
        p = params.with_values(runnable=True, **{"controller.algorithm": algorithm})

        def closed_loop(p: Params = p) -> float:
            return float(simulate(p).wall_time_s)

        loop_s = best_of(repeat, closed_loop)
        out["controllers"][algorithm] = {
            "closed_loop_step_us": 1e6 * loop_s / n,
            "realtime_factor": params.sim.duration / loop_s,
            "step_time_vs_bare_plant": loop_s / plant_s,
        }
    out["goal"] = "composite closed loop >= 50x real time at 1 kHz"
    out["goal_met"] = out["controllers"]["composite"]["realtime_factor"] >= 50.0
    return out


def bench_bag(quick: bool) -> dict[str, Any]:
    from halfcar_ros.bench.bag import run_benchmark

    return run_benchmark(steps=2000 if quick else 5000, repeat=2 if quick else 3)


def bench_graph(quick: bool) -> dict[str, Any]:
    from halfcar_ros.bench.graph import run_benchmark

    return run_benchmark(quick=quick)


def bench_recorder(quick: bool) -> dict[str, Any]:
    from halfcar_ros.bench.recorder import run_benchmark

    return run_benchmark(quick=quick)


def bench_two_hosts(quick: bool) -> dict[str, Any]:
    from halfcar_ros.bench.two_hosts import run_benchmark
    from halfcar_ros.graph.netns import unavailable_reason

    reason = unavailable_reason()
    return {"skipped": reason} if reason is not None else run_benchmark(quick=quick)


def run(argv: list[str] | None = None) -> int:
    parser = OneLineParser(prog="bench", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="bench")
    parser.add_argument("--quick", action="store_true", help="shorter runs (a smoke test of the benchmark)")
    parser.add_argument("--only", default=",".join(SECTIONS), help=f"comma-separated subset of {', '.join(SECTIONS)}")
    args = parser.parse_args(argv)
    wanted = [s for s in args.only.split(",") if s]
    unknown = [s for s in wanted if s not in SECTIONS]
    if unknown:
        print(f"bench: error: unknown section(s) {unknown}; allowed: {', '.join(SECTIONS)}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results: dict[str, Any] = {"machine": _machine(), "sections": {}}
    runners = _runners(args.quick)
    started = time.monotonic()
    results["machine"]["load_before"] = load_average()
    measured_at = figures_block.commit(ROOT)
    results["machine"]["commit"] = measured_at
    for name in wanted:
        print(f"[bench {time.monotonic() - started:6.1f} s] {name} ...", flush=True)
        load_before = load_average()
        try:
            section = runners[name]()
        except Exception as exc:  # a failed section is reported, the others still run
            section = {"error": f"{type(exc).__name__}: {exc}"}
        section["load_average_before_after"] = [load_before, load_average()]
        results["sections"][name] = section
        (out / "results.json").write_text(json.dumps(results, indent=2, default=float), encoding="utf-8")
    results["machine"]["load_after"] = load_average()
    (out / "results.json").write_text(json.dumps(results, indent=2, default=float), encoding="utf-8")
    (out / "results.md").write_text(render_markdown(results), encoding="utf-8")
    print((out / "results.md").read_text(encoding="utf-8"))
    failed = [n for n, s in results["sections"].items() if "error" in s]
    whole = not failed and set(wanted) == set(SECTIONS) and not args.quick
    if whole:  # a whole run: the pages' figures
        _write_pages(results, measured_at)
    print(f"[bench] figure: {plot.draw(results, out / 'bench.png', measured_at)}", flush=True)
    if whole:
        plot.draw(results, ROOT / "doc" / "figures" / "bench.png", measured_at)
    return 1 if failed else 0


def _machine() -> dict[str, Any]:
    """What the figures were measured on: platform, Python, CPUs, package version, date."""
    return {
        "platform": platform.platform(),
        "python": platform.python_version(),
        "cpus": os.cpu_count(),
        "halfcar_ros": __version__,
        "date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime()),
    }


def _runners(quick: bool) -> dict[str, Callable[[], dict[str, Any]]]:
    """Each section's benchmark, by section name."""
    return {
        "offline": lambda: bench_offline(
            defaults().with_values(runnable=True, **{"sim.duration": 2.0 if quick else 5.0})
        ),
        "bag": lambda: bench_bag(quick),
        "graph": lambda: bench_graph(quick),
        "recorder": lambda: bench_recorder(quick),
        "sweep": lambda: bench_sweep(quick),
        "two_hosts": lambda: bench_two_hosts(quick),
    }


def _write_pages(results: dict[str, Any], measured_at: str) -> None:
    """A whole run's figures into doc/performance.md (the bench block) and README.md (its one line)."""
    figures_block.replace_between(
        ROOT / "doc" / "performance.md", figures_block.BEGIN, figures_block.END,
        figures_block.block(results, measured_at),
    )  # fmt: skip
    figures_block.replace_between(
        ROOT / "README.md", figures_block.README_BEGIN, figures_block.README_END,
        figures_block.readme_line(results, measured_at),
    )  # fmt: skip
    print("[bench] wrote the figures into doc/performance.md and README.md", flush=True)


def _flatten(prefix: str, value: Any, rows: list[tuple[str, str]]) -> None:
    if isinstance(value, dict):
        for key, sub in value.items():
            _flatten(f"{prefix}.{key}" if prefix else str(key), sub, rows)
    elif isinstance(value, float):
        rows.append((prefix, f"{value:.4g}"))
    elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
        for i, item in enumerate(value):
            _flatten(f"{prefix}[{i}]", item, rows)
    elif isinstance(value, list) and all(isinstance(v, (int, float)) for v in value):
        rows.append((prefix, ", ".join(f"{v:.3g}" for v in value)))
    else:
        rows.append((prefix, str(value)))


def bench_sweep(quick: bool) -> dict[str, Any]:
    from halfcar_ros.sweep.bench import run_benchmark

    result: dict[str, Any] = run_benchmark(quick)
    return result


def render_markdown(results: dict[str, Any]) -> str:
    m = results["machine"]
    lines = [
        "# halfcar_ros benchmark results",
        "",
        f"{m['date_utc']} UTC, {m['platform']}, Python {m['python']}, {m['cpus']} CPUs, "
        f"halfcar_ros {m['halfcar_ros']}.",
        "Each figure stands next to its baseline measured in the same run.",
        "",
    ]
    for name, section in results["sections"].items():
        lines += [f"## {name}", "", "| figure | value |", "|---|---|"]
        rows: list[tuple[str, str]] = []
        _flatten("", section, rows)
        lines += [f"| {key} | {value} |" for key, value in rows]
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    raise SystemExit(run(argv))


if __name__ == "__main__":
    main()
