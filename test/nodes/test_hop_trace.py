"""hop_trace: off without the variable; with it, a real lockstep graph stamps every point of every step."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from halfcar_ros.graph.processes import package_lib_dir
from halfcar_ros.nodes import hop_trace

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config" / "halfcar.yaml"


def test_a_trace_keeps_the_first_stamp_of_a_step_and_writes_only_the_points_passed(tmp_path: Path) -> None:
    trace = hop_trace.Trace(tmp_path / "t")
    trace.mark("plant_woke", 3)
    first = int(trace.stamps["plant_woke"][3])
    trace.mark("plant_woke", 3)
    trace.mark("plant_woke", hop_trace.CAPACITY)  # beyond the arrays: not traced, no error
    trace.write()
    loaded = hop_trace.load(tmp_path / "t")
    assert list(loaded) == ["plant_woke"] and first > 0
    assert int(loaded["plant_woke"][3]) == first and np.count_nonzero(loaded["plant_woke"]) == 1


def test_without_the_variable_mark_does_nothing() -> None:
    env = {k: v for k, v in os.environ.items() if k != hop_trace.ENV}
    code = "from halfcar_ros.nodes import hop_trace as h; print(h.mark is h._off)"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "True"


def test_a_traced_lockstep_graph_stamps_every_point_of_every_step_in_causal_order(tmp_path: Path) -> None:
    folder, out = tmp_path / "trace", tmp_path / "run"
    result = subprocess.run(
        [
            str(package_lib_dir() / "run_graph"), "--params", str(CONFIG), "--mode", "lockstep", "--duration", "0.5",
            "--no-record", "--quiet", "--domain-id", "133", "--out", str(out),
        ],
        env={**os.environ, hop_trace.ENV: str(folder)}, capture_output=True, text=True, timeout=180,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    steps = int(json.loads((out / "summary.json").read_text())["nodes"]["plant_simulator"]["steps"])
    stamps = hop_trace.load(folder)
    assert set(stamps) == set(hop_trace.POINTS)
    k = np.arange(steps)
    for point in hop_trace.POINTS:
        if not point.endswith("_woke"):  # a loop that found its input in the pass before did not wake for it
            assert np.all(stamps[point][k] > 0), point
    # what the design orders: a state is taken after it was published, a command after it was sent,
    # a step integrated after its command, and the next state published after that
    assert np.all(stamps["controller_state_taken"][k] > stamps["plant_state_publish"][k])
    assert np.all(stamps["plant_command_taken"][k] > stamps["controller_command_publish"][k])
    assert np.all(stamps["plant_advanced"][k] > stamps["plant_command_taken"][k])
    assert np.all(stamps["plant_state_publish"][k + 1] > stamps["plant_advanced"][k])
    # a wake-up, where there was one, came before the take it led to
    for woke, taken in (("controller_woke", "controller_state_taken"), ("plant_woke", "plant_command_taken")):
        seen = stamps[woke][k] > 0
        assert seen.any() and np.all(stamps[woke][k][seen] <= stamps[taken][k][seen]), woke
