"""plant_simulator's lockstep start-up with a road source that sends no preload (as processes).

road_profile sends the first ``ROAD_PRELOAD_ROWS`` rows before the plant starts; another source
(here bag_player playing a recorded road at the recorded speed, 1 row per ms) does not.  The
plant then starts ``ROAD_PRELOAD_WAIT_S`` after row 0 with the rows it has, says so, and the run
still equals the offline simulation.
"""

from __future__ import annotations

import os
import re
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np

from halfcar_ros.bag.reader import load_bag
from halfcar_ros.graph.processes import package_lib_dir
from halfcar_ros.topics import ROAD, STATE

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config" / "halfcar.yaml"
DOMAIN = 47


def test_a_road_without_preload_starts_the_plant_after_the_wait_and_equals_offline(
    tmp_path: Path, start_nodes: Any
) -> None:
    import rclpy

    from halfcar_ros.nodes.inprocess import Collector
    from halfcar_ros.nodes.plant_startup import ROAD_PRELOAD_WAIT_S

    lib = package_lib_dir()
    bag = tmp_path / "offline"
    made = subprocess.run(
        [str(lib / "simulate"), "--params", str(CONFIG), "--controller", "composite", "--duration", "3",
         "--out", str(bag), "--quiet"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert made.returncode == 0, made.stderr
    env = {**os.environ, "ROS_DOMAIN_ID": str(DOMAIN), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    graph = ["--ros-args", "--params-file", str(CONFIG), "-p", "sim.mode:=lockstep", "-p", "sim.duration:=3.0",
             "-p", "controller.algorithm:=composite"]  # fmt: skip
    player = ["--ros-args", "-p", f"bag:={bag}", "-p", f"topics:=[{ROAD.name}]", "-p", "rate:=1.0",
              "-p", "wait_for_subscribers:=1"]  # fmt: skip
    commands = {
        "plant_simulator": [str(lib / "plant_simulator"), *graph],
        "controller": [str(lib / "controller"), *graph],
        "power_monitor": [str(lib / "power_monitor"), *graph],
    }
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=DOMAIN)
    os.environ.pop("ROS_AUTOMATIC_DISCOVERY_RANGE")
    collector = Collector(context, "lockstep", [STATE.name], name="test_observer")
    procs = start_nodes(commands, env)
    try:
        # the road comes last, once the plant's other peers are up (the power monitor subscribes the states
        # after the controller's reader): the plant then waits on the road alone, not on a slow start-up
        # beside other load, which would let the whole road arrive first
        monitor_log = tmp_path / "power_monitor.log"
        deadline = time.monotonic() + 120
        while b"subscribed /halfcar/state" not in monitor_log.read_bytes() and time.monotonic() < deadline:
            time.sleep(0.05)
        commands["bag_player"] = [str(lib / "bag_player"), *player]
        procs.update(start_nodes({"bag_player": commands["bag_player"]}, env))
        deadline = time.monotonic() + 120
        while procs["plant_simulator"].poll() is None and time.monotonic() < deadline:
            collector.take()
            time.sleep(0.01)
        drain = time.monotonic() + 5
        while len(collector.rows[STATE.name]) < 3001 and time.monotonic() < drain:
            collector.take()
            time.sleep(0.01)
        codes = {name: proc.wait(timeout=30) for name, proc in procs.items()}
    finally:
        collector.node.destroy_node()
        rclpy.shutdown(context=context)
    plant_log = (tmp_path / "plant_simulator.log").read_text()
    assert codes == dict.fromkeys(commands, 0), {name: (tmp_path / f"{name}.log").read_text()[-600:] for name in codes}
    assert f"of the preload 0..3000 ({ROAD_PRELOAD_WAIT_S:g} s after row 0; the road source sends no preload)" in (
        plant_log
    ), plant_log
    reference = load_bag(bag).rows[STATE.name]
    got = collector.array(STATE.name)
    assert got.shape == reference.shape == (3001, STATE.size)
    np.testing.assert_allclose(got, reference, rtol=0.0, atol=1e-9)


def test_a_diverging_plant_node_fails_the_run_with_the_step_and_state_instead_of_publishing_it() -> None:
    from halfcar_ros.nodes.inprocess import run_inprocess

    result = run_inprocess(
        str(CONFIG), {"vehicle.m_f": 1.0, "sim.duration": 1.0}, domain_id=DOMAIN + 1, timeout_s=120.0
    )
    plant = result.summaries["plant_simulator"]
    assert result.exit_codes["plant_simulator"] == 1
    match = re.search(r"the plant diverged in step (\d+) -> \d+", plant["error"] or "")
    assert match, plant["error"]
    states = result.topics[STATE.name]
    # states 0..k published, none of the diverged one
    assert states.shape[0] == int(match.group(1)) + 1 and np.isfinite(states).all()
