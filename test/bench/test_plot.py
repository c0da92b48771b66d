"""The bench's picture: every run drawn where its figure says, a section that did not run said so."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from halfcar_ros.bench import plot

GRAPH: dict[str, Any] = {
    "lockstep": {
        "separate": {"cpu_us_per_step_by_process": {"plant_simulator": 130.0, "controller": 120.0},
                     "ping_pong_cpu_us_per_round_trip_median": 190.0,
                     "runs": [{"ratio": 1.4}, {"ratio": None}, {"ratio": 1.5}]},
    },
    "realtime": {"separate_alone": {"cores_by_run": [0.61, 0.7, None], "deadline_miss_fraction_by_run": [0.0, 2e-4]},
                 "stall_probed": {"runs": [{"deadline_miss_fraction": 1e-3,
                                            "deadline_miss_fraction_outside_machine_stalls": 1e-4}]}},
}  # fmt: skip


def _points(ax: Any) -> list[tuple[float, float]]:
    """Every marker drawn as data (dots, crosses), not the goal lines."""
    out = []
    for line in ax.get_lines():
        if line.get_linestyle() == "None":
            out += list(zip(line.get_xdata(), line.get_ydata(), strict=True))
    return out


def test_every_run_is_a_dot_at_its_figure_and_a_failed_run_is_left_out() -> None:
    fig, axes = plt.subplots(2, 2)
    try:
        plot.lockstep_ratio(axes[0][0], GRAPH, {"lockstep": {"ratio_by_run": [1.45, 1.6]}})
        assert sorted(x for x, _ in _points(axes[0][0])) == [1.4, 1.45, 1.5, 1.6]
        plot.realtime_cores(axes[0][1], GRAPH)
        assert sorted(y for _, y in _points(axes[0][1])) == [0.61, 0.7]
        plot.realtime_misses(axes[1][0], GRAPH)
        # no miss is drawn on the floor (1e-4 %); the probed run's misses and the part outside the stalls
        assert sorted(y for _, y in _points(axes[1][0])) == [1e-4, 0.01, 0.02, 0.1]
        plot.lockstep_cpu(axes[1][1], GRAPH)
        widths = sorted(patch.get_width() for patch in axes[1][1].patches)
        assert widths == [120.0, 130.0]
    finally:
        plt.close(fig)


def test_the_picture_of_a_run_without_a_graph_section_says_what_was_not_measured(tmp_path: Path) -> None:
    fig, ax = plt.subplots()
    try:
        plot.realtime_cores(ax, None)
        assert [t.get_text() for t in ax.texts] == ["not measured in this run"]
    finally:
        plt.close(fig)
    path = plot.draw({"machine": {"commit": "abc1234"}, "sections": {"graph": {"error": "boom"}}}, tmp_path / "b.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_command_draws_from_results_json_and_names_a_bad_file_in_one_line(tmp_path: Path) -> None:
    results = tmp_path / "results.json"
    results.write_text(json.dumps({"machine": {}, "sections": {"graph": GRAPH}}))
    done = subprocess.run(
        [sys.executable, "-m", "halfcar_ros.bench.plot", str(results)], capture_output=True, text=True
    )
    assert done.returncode == 0 and (tmp_path / "bench.png").is_file(), done.stderr
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    done = subprocess.run([sys.executable, "-m", "halfcar_ros.bench.plot", str(bad)], capture_output=True, text=True)
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and done.stderr.startswith(f"plot: error: {bad}: cannot read the results")
