"""Live tuning in a realtime run of the whole graph: a change of k_1 at t = 2 s, as ``ros2 param set`` makes it.

This process joins the run's domain with a node of its own (an extra /halfcar/state subscriber, so
the plant waits for it) and calls the controller's SetParameters service with rclpy's parameter
client: at t = 1 s with a value the params file would refuse, at t = 2 s with k_1 = 12.  The bag,
the controller's summary and ``analyze`` must show the one change, and nothing of the refused one.
"""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path
from typing import Any

from halfcar_ros.bag.reader import load_bag
from halfcar_ros.graph.processes import package_lib_dir
from halfcar_ros.nodes.context import ros_context
from halfcar_ros.nodes.reports import PARAMETER_CHANGED
from halfcar_ros.topics import STATE, STATUS_TOPIC

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config" / "halfcar.yaml"
DOMAIN = 168


def _context() -> Any:

    context = ros_context(DOMAIN)
    return context


def test_a_live_change_of_k1_at_2s_is_in_the_bag_and_in_the_analysis_and_a_refused_one_nowhere(
    tmp_path: Path,
) -> None:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from std_msgs.msg import Float64MultiArray

    from halfcar_ros.nodes.qos import latest_only_qos

    out = tmp_path / "rt"
    context = _context()
    node = rclpy.create_node("tuner", context=context)
    latest: dict[str, float] = {"t": -1.0}
    node.create_subscription(Float64MultiArray, STATE.name, lambda m: latest.update(t=m.data[0]), latest_only_qos())
    client = AsyncParameterClient(node, "controller")
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    results: dict[str, Any] = {}
    try:
        graph = subprocess.Popen(
            [str(package_lib_dir() / "run_graph"), "--params", str(CONFIG), "--controller", "composite",
             "--mode", "realtime", "--duration", "4", "--out", str(out), "--domain-id", str(DOMAIN),
             "--extra-subscribers", "1", "--quiet"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        deadline = time.monotonic() + 240
        plan = [("refused", 1.0, -1.0), ("taken", 2.0, 12.0)]  # (what, at t [s], k_1)
        futures: dict[str, Any] = {}
        while graph.poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
            ready = client.services_are_ready()  # a request sent before the service matched is lost
            for what, at, value in plan:
                if what not in futures and latest["t"] >= at and ready:
                    futures[what] = client.set_parameters([Parameter("controller.k_1", value=value)])
            for what, future in futures.items():
                if what not in results and future.done():
                    results[what] = future.result().results[0]
        stdout, stderr = graph.communicate(timeout=60)
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
    assert graph.returncode == 0, stdout + stderr
    refused, taken = results["refused"], results["taken"]
    assert not refused.successful and "parameter 'controller.k_1': got -1.0; allowed" in refused.reason
    assert taken.successful, taken.reason
    # the bag: one change, of k_1, from a step at or after t = 2 s, and nothing of the refused value
    bag = load_bag(out)
    events = [json.loads(text) for text in bag.topics[STATUS_TOPIC]["data"]]
    changes = [e for e in events if e.get("event") == PARAMETER_CHANGED]
    (change,) = changes
    assert (change["node"], change["name"]) == ("controller", "controller.k_1")
    assert (change["old"], change["new"]) == (10.0, 12.0)
    assert 2.0 <= change["t"] < 4.0 and change["k"] == round(change["t"] * 1000)
    summary = json.loads((out / "logs" / "summary.json").read_text())
    recorded = [{key: change[key] for key in ("name", "old", "new", "t", "k")}]
    assert summary["nodes"]["controller"]["parameter_changes"] == recorded
    # analyze lists it in the run's notes
    report = tmp_path / "report"
    result = subprocess.run(
        [str(package_lib_dir() / "analyze"), str(out), "--out", str(report), "--no-figures", "--quiet"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    run = json.loads((report / "metrics.json").read_text())["runs"]["composite"]
    assert run["parameter_changes"][0]["name"] == "controller.k_1"
    assert any(note.startswith(f"live parameter change at t = {change['t']:.3f} s") for note in run["notes"])
    assert "controller.k_1 10.0 -> 12.0" in (report / "metrics.md").read_text()
