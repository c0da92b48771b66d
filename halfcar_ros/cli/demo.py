"""``make demo``: the paper's comparison on the real node graph, recorded, analysed, reported.

For each controller (passive, conventional, composite) it runs ``run_graph`` (every node its own
process, as ``ros2 run`` starts it; recorder on) and then ``analyze`` on the three bags, and
writes ``<out>/<controller>/`` (the bags) and ``<out>/report/`` (report.md, metrics.json,
metrics.md, claims.md, figures).  ``--backend offline`` uses ``simulate`` instead of the graph
(same numbers in lockstep, no ROS needed).

The demo owns its output folder: a previous demo's results in ``<out>`` are replaced.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import time
from pathlib import Path

from halfcar_ros import __version__
from halfcar_ros.cli.common import OneLineParser, UsageError, run_main
from halfcar_ros.core.params import ALGORITHMS, MODES, PAPER_ALGORITHMS, Params, dump_params_yaml, load_params

SCENARIOS = {"seed": "halfcar.yaml", "bump": "bump.yaml", "iso_c": "iso_c.yaml"}
MARKER = ".halfcar_demo"


def package_share() -> Path:
    """The installed share/halfcar_ros (colcon install), or the source tree's root."""
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("halfcar_ros"))
    except Exception:  # no ament index: running from the source tree
        return Path(__file__).resolve().parents[2]


def executable(name: str) -> list[str]:
    """The command that ``ros2 run halfcar_ros <name>`` would run."""
    try:
        from ament_index_python.packages import get_package_prefix

        exe = Path(get_package_prefix("halfcar_ros")) / "lib" / "halfcar_ros" / name
        if os.access(exe, os.X_OK):
            return [str(exe)]
    except Exception:
        pass
    module = {
        "run_graph": "halfcar_ros.cli.run_graph",
        "analyze": "halfcar_ros.cli.analyze",
        "simulate": "halfcar_ros.cli.simulate",
    }[name]
    return [sys.executable, "-c", f"import {module} as m; m.main()"]


def resolve_scenario(scenario: str) -> Path:
    if scenario in SCENARIOS:
        for base in (package_share() / "config", Path(__file__).resolve().parents[2] / "config"):
            if (base / SCENARIOS[scenario]).is_file():
                return base / SCENARIOS[scenario]
    path = Path(scenario)
    if path.is_file():
        return path
    raise UsageError(f"SCENARIO '{scenario}': allowed: {', '.join(SCENARIOS)} or an existing params file")


def stage(text: str, started: float) -> None:
    print(f"[demo {time.monotonic() - started:6.1f} s] {text}", flush=True)


def build_parser() -> OneLineParser:
    parser = OneLineParser(prog="demo", description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default="seed", help=f"{', '.join(SCENARIOS)} or a params file")
    parser.add_argument("--mode", default="lockstep", help=f"timing mode: {', '.join(MODES)}")
    parser.add_argument("--backend", default="graph", choices=("graph", "offline"))
    parser.add_argument("--out", default="runs/demo")
    parser.add_argument(
        "--controllers",
        default=",".join(PAPER_ALGORITHMS),
        help=f"comma-separated laws (default: the seed paper's, {','.join(PAPER_ALGORITHMS)}; also skyhook)",
    )
    parser.add_argument("--no-figures", action="store_true", help="skip the figures (faster)")
    parser.add_argument("--duration", type=float, help="simulated seconds (default: the scenario's sim.duration)")
    return parser


def check_args(args: argparse.Namespace) -> tuple[list[str], Path, Params]:
    """The controllers, the params file and its parameters, all validated before anything runs."""
    if args.duration is not None and not args.duration > 0:
        raise UsageError(f"--duration must be positive, got {args.duration}")
    if args.mode not in MODES:
        raise UsageError(f"MODE '{args.mode}': allowed: {', '.join(MODES)}")
    controllers = [c for c in args.controllers.split(",") if c]
    for c in controllers:
        if c not in ALGORITHMS:
            raise UsageError(f"controller '{c}': allowed: {', '.join(ALGORITHMS)}")
    params_file = resolve_scenario(args.scenario)
    overrides = {"sim.duration": float(args.duration)} if args.duration is not None else {}
    return controllers, params_file, load_params(params_file, overrides=overrides)


def run_command(args: argparse.Namespace, params_file: Path, params: Params, controller: str, bag: Path) -> list[str]:
    """The run_graph (or, offline, simulate) command that records ``controller``'s run into ``bag``."""
    extra = ["--duration", f"{params.sim.duration!r}"]
    if args.backend == "graph":
        return [
            *executable("run_graph"),
            "--params",
            str(params_file),
            "--controller",
            controller,
            "--mode",
            args.mode,
            "--out",
            str(bag),
            # realtime: which deadline misses were the machine's (analyze notes them per run)
            *(["--stall-probe"] if args.mode == "realtime" else []),
            *extra,
        ]
    return [
        *executable("simulate"),
        "--params",
        str(params_file),
        "--controller",
        controller,
        "--out",
        str(bag),
        *extra,
    ]


def run(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    controllers, params_file, params = check_args(args)
    out = Path(args.out)
    prepare_output(out)
    started = time.monotonic()
    stage(
        f"scenario {args.scenario} ({params_file}), mode {args.mode}, backend {args.backend}, "
        f"{params.sim.duration:g} s at {params.sim.rate_hz:g} Hz",
        started,
    )
    bags: list[Path] = []
    for i, controller in enumerate(controllers, 1):
        bag = out / controller
        stage(f"run {i}/{len(controllers)}: {controller}", started)
        command = run_command(args, params_file, params, controller, bag)
        result = subprocess.run(command, text=True)  # its progress (simulated time / duration) shows through
        if result.returncode != 0:
            raise SystemExit(f"demo: run '{controller}' failed (exit {result.returncode}); see the message above")
        bags.append(bag)
    report = out / "report"
    stage(f"analysing {len(bags)} bags -> {report}", started)
    figures = ["--no-figures"] if args.no_figures else []
    result = subprocess.run([*executable("analyze"), *map(str, bags), "--out", str(report), *figures], text=True)
    if result.returncode != 0:
        raise SystemExit(f"demo: analysis failed (exit {result.returncode})")
    write_report(report, params_file, params, args, bags, time.monotonic() - started)
    stage(f"done: {report / 'report.md'} (total {time.monotonic() - started:.1f} s)", started)
    degraded = degraded_runs(report / "metrics.json")
    for name, reasons in degraded.items():
        print(f"demo: error: run '{name}' is degraded, its claims are not decided: {'; '.join(reasons)}", flush=True)
    return 1 if degraded else 0


def degraded_runs(metrics_json: Path) -> dict[str, list[str]]:
    """The runs ``analyze`` flagged as degraded (realtime runs whose controller was not fully in the loop)."""
    doc = json.loads(metrics_json.read_text(encoding="utf-8"))
    runs = doc.get("runs", {}) if isinstance(doc, dict) else {}
    return {name: list(run.get("degraded") or []) for name, run in runs.items() if run.get("degraded")}


def prepare_output(out: Path) -> None:
    """Replace a previous demo's results; refuse to touch a folder the demo did not make."""
    if out.exists():
        if not (out / MARKER).exists():
            raise UsageError(f"--out {out} exists and was not made by the demo; choose another folder or remove it")
        shutil.rmtree(out)
    out.mkdir(parents=True)
    (out / MARKER).write_text("made by halfcar_ros demo; replaced by the next demo run\n", encoding="utf-8")


def write_report(
    report: Path, params_file: Path, params: Params, args: argparse.Namespace, bags: list[Path], elapsed: float
) -> None:
    """report.md: what ran, the metrics table, the figures, the claims, the energy balance, the run health."""
    metrics_md = (report / "metrics.md").read_text(encoding="utf-8") if (report / "metrics.md").exists() else ""
    claims_md = (report / "claims.md").read_text(encoding="utf-8") if (report / "claims.md").exists() else ""
    metrics = (
        json.loads((report / "metrics.json").read_text(encoding="utf-8")) if (report / "metrics.json").exists() else {}
    )
    figures = sorted(p.name for p in report.glob("*.png"))
    versions = package_versions()
    lines = [
        "# halfcar_ros demo report",
        "",
        f"Scenario `{args.scenario}` (`{params_file}`), mode `{args.mode}`, backend `{args.backend}`; "
        f"{params.sim.duration:g} s at {params.sim.rate_hz:g} Hz ({params.sim.steps} steps, "
        f"{params.sim.substeps} RK4 substep(s)); road `{params.road.type}` at {params.road.speed:g} m/s.",
        f"Runs: {', '.join(f'[{b.name}](../{b.name})' for b in bags)}. Total time {elapsed:.1f} s.",
        "",
        *(
            f"**Degraded run `{name}`** (its controller was not fully in the loop; no claim is decided on it): "
            f"{'; '.join(reasons)}."
            for name, reasons in degraded_runs(report / "metrics.json").items()
        ),
        "",
        "Versions: " + ", ".join(f"{k} {v}" for k, v in versions.items()) + f"; {platform.platform()}, "
        f"{os.cpu_count()} cores.",
        "",
        "## Metrics",
        "",
        strip_title(metrics_md),
        "",
        "## The paper's claims",
        "",
        strip_title(claims_md),
        "",
        "## Energy balance: where the road's energy went",
        "",
        energy_balance_table(metrics),
        "",
        "## Run health (node summaries)",
        "",
        run_health(bags),
        "",
        "## Figures",
        "",
    ]
    lines += [f"![{name}]({name})" for name in figures]
    lines += ["", "## Parameters", "", "```yaml", dump_params_yaml(params).rstrip(), "```", ""]
    (report / "report.md").write_text("\n".join(lines), encoding="utf-8")


def strip_title(markdown: str) -> str:
    body = markdown.strip().splitlines()
    if body and body[0].startswith("# "):
        body = body[1:]
    return "\n".join(body).strip()


def energy_balance_table(metrics: dict[str, object]) -> str:
    """The energy-balance terms of every run (metrics whose name starts with ``energy_balance``)."""
    runs = metrics.get("runs", metrics) if isinstance(metrics, dict) else {}
    if not isinstance(runs, dict) or not runs:
        return "(no metrics)"
    names: list[str] = []
    for entry in runs.values():
        if isinstance(entry, dict):
            for key in entry.get("metrics", entry):
                if key.startswith("energy_balance") and key not in names:
                    names.append(key)
    if not names:
        return "(the analysis reported no energy-balance terms)"
    header = "| term | unit | " + " | ".join(runs) + " |"
    rows = [header, "|---|---|" + "---|" * len(runs)]
    for name in names:
        cells = []
        unit = ""
        for entry in runs.values():
            metric = entry.get("metrics", entry).get(name, {}) if isinstance(entry, dict) else {}
            unit = metric.get("unit", unit) if isinstance(metric, dict) else unit
            value = metric.get("value") if isinstance(metric, dict) else None
            cells.append(f"{value:.4g}" if isinstance(value, (int, float)) else "-")
        rows.append(f"| {name} | {unit} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def run_health(bags: list[Path]) -> str:
    """Each run's node summary lines (messages in/out, rejected, deadline misses, fallbacks)."""
    lines: list[str] = []
    for bag in bags:
        summary_file = next((p for p in (bag / "logs" / "summary.json", bag / "summary.json") if p.is_file()), None)
        if summary_file is None:
            lines.append(f"- `{bag.name}`: offline run (no nodes)")
            continue
        summary = json.loads(summary_file.read_text(encoding="utf-8"))
        run = summary.get("run", {})
        lines.append(
            f"- `{bag.name}`: {run.get('mode', '?')}, wall time {run.get('wall_time_s', float('nan')):.1f} s, "
            f"ok: {run.get('ok')}" + (f", error: {run['error']}" if run.get("error") else "")
        )
        for node, entry in summary.get("nodes", {}).items():
            lines.append(f"  - {node}: {entry.get('summary_line', '')}")
    return "\n".join(lines)


def package_versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {"halfcar_ros": __version__, "python": platform.python_version()}
    for dist in ("ros-jazzy-rclpy", "numpy", "scipy", "mcap", "rosbags", "matplotlib"):
        try:
            out[dist] = version(dist)
        except PackageNotFoundError:
            out[dist] = "absent"
    return out


def main(argv: list[str] | None = None) -> None:
    run_main(run, argv)


if __name__ == "__main__":
    main()
