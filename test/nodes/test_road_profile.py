"""road_profile in lockstep, as processes: the preload goes out, the node stays while the plant lives.

With every row out, road_profile still holds them (TRANSIENT_LOCAL) for a reader that matches
late, so it must stay until the plant's final step; a plant that goes away early (here: Ctrl-C
before it ever started) ends it too, with one line.
"""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path
from typing import Any

from halfcar_ros.graph.processes import package_lib_dir
from halfcar_ros.topics import ROAD, ROAD_PRELOAD_ROWS

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config" / "halfcar.yaml"
DOMAIN = 44


def test_road_profile_preloads_stays_for_a_late_reader_and_leaves_with_the_plant(
    tmp_path: Path, start_nodes: Any
) -> None:
    import rclpy
    from std_msgs.msg import Float64MultiArray

    from halfcar_ros.nodes.qos import qos_for
    from halfcar_ros.nodes.runner import make_executor

    env = {
        **os.environ,
        "ROS_DOMAIN_ID": str(DOMAIN),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "HALFCAR_SUMMARY_DIR": str(tmp_path),
    }
    args = ["--ros-args", "--params-file", str(CONFIG), "-p", "sim.mode:=lockstep", "-p", "sim.duration:=2.0"]
    procs = start_nodes(
        {name: [str(package_lib_dir() / name), *args] for name in ("plant_simulator", "road_profile")}, env
    )
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=DOMAIN)
    os.environ.pop("ROS_AUTOMATIC_DISCOVERY_RANGE")
    node = rclpy.create_node("late_reader", context=context)
    got: list[bytes] = []
    node.create_subscription(Float64MultiArray, ROAD.name, got.append, qos_for("lockstep"), raw=True)
    executor = make_executor(context)
    executor.add_node(node)
    try:
        deadline = time.monotonic() + 90
        while len(got) < 2001 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        # every row of the 2 s run came out before the plant stepped (it has no controller) and
        # this late reader got them all from road_profile, which is still there
        assert len(got) == 2001 <= ROAD_PRELOAD_ROWS
        # road_profile stays once it has seen the plant (only then can it notice the plant leave)
        road_log = tmp_path / "road_profile.log"
        while "staying until the plant's final step" not in road_log.read_text() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        time.sleep(0.5)
        assert procs["road_profile"].poll() is None
        procs["plant_simulator"].send_signal(signal.SIGINT)
        assert procs["plant_simulator"].wait(timeout=30) == 0
        assert procs["road_profile"].wait(timeout=30) == 0
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
    text = (tmp_path / "road_profile.log").read_text()
    assert "the plant's /clock is gone at step 0; exiting" in text, text
    summary = json.loads((tmp_path / "road_profile.summary.json").read_text())
    assert (summary["exit_code"], summary["rows_published"]) == (0, 2001)


def test_the_preload_and_the_lead_fit_in_the_readers_slack() -> None:
    """Rows published ahead of the plant never exceed the lockstep history depth (no reader can lose one)."""
    from halfcar_ros.nodes.road_profile import BATCH, LEAD
    from halfcar_ros.topics import GRAPH_QOS

    assert ROAD_PRELOAD_ROWS + LEAD + BATCH <= GRAPH_QOS["lockstep"].depth


def test_road_profile_warns_at_start_when_a_csv_road_ends_before_the_run(tmp_path: Path, start_nodes: Any) -> None:
    road = tmp_path / "road.csv"
    road.write_text("time,height\n0.0,0.0\n0.5,0.01\n1.0,0.0\n")
    env = {
        **os.environ,
        "ROS_DOMAIN_ID": str(DOMAIN + 1),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "HALFCAR_SUMMARY_DIR": str(tmp_path),
    }
    args = ["--ros-args", "--params-file", str(CONFIG), "-p", "road.type:=csv", "-p", f"road.csv_path:={road}",
            "-p", "sim.duration:=3.0"]  # fmt: skip
    (proc,) = start_nodes({"road_profile": [str(package_lib_dir() / "road_profile"), *args]}, env).values()
    log = tmp_path / "road_profile.log"
    expected = f"road.csv_path {road}: the profile ends at t = 1 s (front wheel) and the run lasts 3 s"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and "road csv" not in log.read_text() and proc.poll() is None:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=30) == 0
    lines = [line for line in log.read_text().splitlines() if expected in line]
    assert len(lines) == 1 and "WARN" in lines[0], log.read_text()
    # stopped before any plant step: 0 steps (as every node says), not -1
    assert json.loads((tmp_path / "road_profile.summary.json").read_text())["steps_done"] == 0
    assert "summary: steps 0," in log.read_text()
