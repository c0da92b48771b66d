"""examples/skyhook_controller.py as the external controller of ``run_graph --controller external``, in both modes.

The example imports nothing of halfcar_ros; the references here are the built-in skyhook law's
offline run (``simulate``, the graph's oracle) and what the bag and summary.json must say of it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from halfcar_ros.analysis.runs import load_run
from halfcar_ros.bag.record import write_run
from halfcar_ros.core.params import load_params
from halfcar_ros.core.simulation import simulate
from halfcar_ros.graph.processes import package_lib_dir
from halfcar_ros.topics import STATE

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config" / "halfcar.yaml"
EXAMPLE = ROOT / "examples" / "skyhook_controller.py"


def run_with_example(
    out: Path,
    mode: str,
    domain: int,
    controller: str,
    example_args: tuple[str, ...] = (),
    graph_args: tuple[str, ...] = (),
) -> tuple[subprocess.CompletedProcess[str], subprocess.CompletedProcess[str]]:
    """run_graph with ``--controller <controller>`` and the example started beside it, as a user would:
    run_graph first, the example a moment later in the run's domain.  Both outcomes."""
    graph = subprocess.Popen(
        [str(package_lib_dir() / "run_graph"), "--params", str(CONFIG), "--controller", controller, "--mode", mode,
         "--duration", "2", "--out", str(out), "--domain-id", str(domain), "--timeout", "120", *graph_args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    time.sleep(1.0)
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    example = subprocess.Popen(
        [sys.executable, str(EXAMPLE), "--ros-args", "--params-file", str(CONFIG), "-p", "sim.duration:=2.0",
         "-p", f"sim.mode:={mode}", *example_args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )  # fmt: skip
    try:
        g_out, g_err = graph.communicate(timeout=240)
        e_out, e_err = example.communicate(timeout=60)
    finally:
        for proc in (graph, example):
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    return (
        subprocess.CompletedProcess(graph.args, graph.returncode, g_out, g_err),
        subprocess.CompletedProcess(example.args, example.returncode, e_out, e_err),
    )


def _summary(out: Path) -> dict[str, Any]:
    return json.loads((out / "logs" / "summary.json").read_text())


def test_lockstep_run_of_the_example_equals_the_built_in_skyhook_offline_run(tmp_path: Path) -> None:
    out = tmp_path / "ext"
    graph, example = run_with_example(out, "lockstep", 165, "external:skyhook_controller")
    assert graph.returncode == 0, graph.stdout + graph.stderr
    assert example.returncode == 0, example.stderr
    assert "External controller: run_graph runs the road" in graph.stdout and "ROS_DOMAIN_ID=165" in graph.stdout
    summary = _summary(out)
    assert summary["run"]["controller"] == "external:skyhook_controller" and "controller" not in summary["nodes"]
    (node,) = summary["run"]["external_controller"]["nodes"]
    assert node == {"node": "skyhook_controller", "namespace": "/", "qos_matched": True, "announced_parameters": True}
    # every state equals the built-in skyhook's offline run
    reference = simulate(load_params(CONFIG, overrides={"sim.duration": 2.0, "controller.algorithm": "skyhook"}))
    run = load_run(out)
    got = np.column_stack([run.topics[STATE.name][name] for name in STATE.fields])
    assert got.shape == (2001, STATE.size)
    np.testing.assert_allclose(got, reference.topics[STATE.name], rtol=0.0, atol=1e-9)
    # named by its own announcement, never as a built-in law
    assert run.controller == "external:skyhook" and not run.builtin
    # analysed side by side with the built-in skyhook's run of the same scenario, in one table and set of figures
    builtin = write_run(reference, tmp_path / "builtin")
    result = subprocess.run(
        [str(package_lib_dir() / "analyze"), str(out), str(builtin), "--out", str(tmp_path / "report"), "--quiet"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    doc = json.loads((tmp_path / "report" / "metrics.json").read_text())
    assert set(doc["runs"]) == {"skyhook", "external:skyhook"}
    ours, theirs = doc["runs"]["skyhook"], doc["runs"]["external:skyhook"]
    assert ours["builtin"] and not theirs["builtin"] and ours["scenario"] == theirs["scenario"]
    for name in ("body_acc_weighted_rms", "energy_act_consumed", "tyre_load_ratio_peak_front"):
        assert np.isclose(theirs["metrics"][name]["value"], ours["metrics"][name]["value"], rtol=1e-9, atol=0.0)
    (scenario,) = doc["claims"]
    assert all(claim["verdict"] == "not decided" for claim in scenario["claims"])
    table = (tmp_path / "report" / "metrics.md").read_text()
    assert "| `skyhook` | `external:skyhook` |" in table
    assert "body.png" in doc["figures"] and (tmp_path / "report" / "body.png").stat().st_size > 10000


def test_composed_rig_with_the_example_equals_the_built_in_skyhook_offline_run(tmp_path: Path) -> None:
    """``--composed`` with an external controller: the rig's three nodes in one process (rig_container)."""
    out = tmp_path / "ext_composed"
    graph, example = run_with_example(out, "lockstep", 168, "external", graph_args=("--composed",))
    assert graph.returncode == 0, graph.stdout + graph.stderr
    assert example.returncode == 0, example.stderr
    summary = _summary(out)
    assert set(summary["run"]["cpu"]["by_process"]) == {"rig_container", "recorder"}
    assert set(summary["nodes"]) == {"plant_simulator", "road_profile", "power_monitor", "recorder"}
    reference = simulate(load_params(CONFIG, overrides={"sim.duration": 2.0, "controller.algorithm": "skyhook"}))
    run = load_run(out)
    got = np.column_stack([run.topics[STATE.name][name] for name in STATE.fields])
    np.testing.assert_allclose(got, reference.topics[STATE.name], rtol=0.0, atol=1e-9)


def test_realtime_run_of_the_example_that_announced_nothing_is_named_after_its_node(tmp_path: Path) -> None:
    out = tmp_path / "rt"
    graph, example = run_with_example(out, "realtime", 166, "external", ("-p", "announce:=false"))
    assert graph.returncode == 0, graph.stdout + graph.stderr
    assert example.returncode == 0, example.stderr
    summary = _summary(out)
    assert summary["run"]["controller"] == "external"
    (node,) = summary["run"]["external_controller"]["nodes"]
    assert node["node"] == "skyhook_controller" and node["announced_parameters"] is False
    plant = summary["nodes"]["plant_simulator"]
    assert plant["steps_done"] == 2000
    assert plant["fallback_steps"] < 2000  # its commands were applied (how fresh: the benchmark's business)
    run = load_run(out)
    assert run.controller == "external:skyhook_controller" and not run.builtin
    assert any("announced nothing" in note for note in run.notes)
