"""End to end: the demo through the real node graph (processes, DDS, recorder, bags, analysis)
gives the same metrics as the offline reference loop, and writes the whole report."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

# Metrics that describe the run's timing rather than its physics.
TIMING = {"hil_command_age_max", "hil_passive_fallback_share"}


def run_demo(out: Path, backend: str, domain: int, figures: bool) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", HALFCAR_DOMAIN_ID=str(domain))
    command = [sys.executable, "-m", "halfcar_ros.cli.demo", "--backend", backend, "--out", str(out)]
    command += ["--duration", "1.0", "--controllers", "passive,composite"]
    if not figures:
        command.append("--no-figures")
    return subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)


def metric_values(report: Path) -> dict[str, dict[str, float | None]]:
    doc = json.loads((report / "metrics.json").read_text(encoding="utf-8"))
    runs = doc["runs"]
    return {name: {k: v["value"] for k, v in run["metrics"].items()} for name, run in runs.items()}


def test_graph_demo_equals_offline_and_writes_the_report(tmp_path: Path) -> None:
    graph = run_demo(tmp_path / "graph", "graph", 24, figures=True)
    assert graph.returncode == 0, graph.stdout + graph.stderr
    offline = run_demo(tmp_path / "offline", "offline", 25, figures=False)
    assert offline.returncode == 0, offline.stdout + offline.stderr

    report = tmp_path / "graph" / "report"
    for name in ("report.md", "metrics.json", "metrics.md", "claims.md", "body.png", "estimates.png"):
        assert (report / name).is_file(), name
    text = (report / "report.md").read_text(encoding="utf-8")
    for heading in ("## Metrics", "## The paper's claims", "## Energy balance", "## Run health", "## Figures"):
        assert heading in text
    assert "energy_balance_road_work" in text and "holds" in text

    live, reference = metric_values(report), metric_values(tmp_path / "offline" / "report")
    assert live.keys() == reference.keys() == {"passive", "composite"}
    compared = 0
    for run in live:
        for name, value in reference[run].items():
            if name in TIMING or value is None or name not in live[run]:
                continue
            other = live[run][name]
            assert other is not None and math.isclose(other, value, rel_tol=1e-9, abs_tol=1e-12), (
                run,
                name,
                other,
                value,
            )
            compared += 1
    assert compared > 100
