"""The peer probe and the rejoin it triggers.

* In one process, over real DDS: a probe hears the peer's latched announcement, and only that
  peer's; with the peer present and never heard, it is deaf after its timeout, and never while the
  peer is absent.
* A node past the runner's last rejoin only says so and goes on.
* A realtime controller process beside a stand-in plant (this test's node ``plant_simulator``) whose
  state writer is there but whose announcement never comes: the controller says so, starts again on
  a new participant, and answers the states once they come, with the rejoin in its summary.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
from std_msgs.msg import Float64MultiArray, String

from halfcar_ros.graph.processes import package_lib_dir
from halfcar_ros.nodes.peer_probe import PROBE_DEPTH, PROBE_TIMEOUT_S, PeerProbe
from halfcar_ros.nodes.polling import ignore_message
from halfcar_ros.nodes.qos import latched_qos
from halfcar_ros.topics import COMMAND, PARAMETERS_TOPIC, STATE

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config" / "halfcar.yaml"


def announcement(role: str) -> String:
    return String(data=json.dumps({"node": role, "role": role}))


def test_the_probe_hears_the_peer_and_is_deaf_only_while_the_peer_is_there() -> None:
    import rclpy
    from rclpy.node import Node

    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "OFF"
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=141)
    peer = Node("plant_simulator", context=context)
    other = Node("road_profile", context=context)
    listener = Node("listener", context=context)
    try:
        other.create_publisher(String, PARAMETERS_TOPIC, latched_qos()).publish(announcement("road_profile"))

        def probe(timeout_s: float) -> PeerProbe:
            reader = listener.create_subscription(
                String, PARAMETERS_TOPIC, ignore_message, latched_qos(PROBE_DEPTH), raw=True
            )
            return PeerProbe(reader, "plant_simulator", timeout_s=timeout_s)

        deaf = probe(0.3)
        time.sleep(0.5)  # the road's announcement has arrived: not the peer's
        assert not deaf.hear()
        assert not deaf.deaf(False, 100.0) and not deaf.deaf(False, 200.0)  # absent: never deaf
        assert not deaf.deaf(True, 300.0) and not deaf.deaf(True, 300.2)
        assert deaf.deaf(True, 300.3)
        assert not deaf.deaf(False, 300.4) and not deaf.deaf(True, 300.5)  # gone and back: counts again

        peer.create_publisher(String, PARAMETERS_TOPIC, latched_qos()).publish(announcement("plant_simulator"))
        late = probe(0.3)  # a reader created after the announcement still gets it (latched)
        deadline = time.monotonic() + 10
        while not (late.hear() and deaf.hear()) and time.monotonic() < deadline:
            time.sleep(0.01)
        assert late.heard and deaf.heard
        assert not late.deaf(True, 0.0) and not late.deaf(True, 1e6)
    finally:
        for node in (peer, other, listener):
            node.destroy_node()
        rclpy.shutdown(context=context)


def test_past_the_last_rejoin_a_node_says_so_and_goes_on() -> None:
    import rclpy

    from halfcar_ros.nodes.controller import ControllerNode

    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "OFF"
    context = rclpy.Context()
    args = ["--ros-args", "--params-file", str(CONFIG), "-p", "sim.mode:=realtime"]
    rclpy.init(args=args, context=context, domain_id=143)
    try:
        first = ControllerNode(context=context, params_source=str(CONFIG))
        first.request_rejoin("deaf")
        assert first.done and first.rejoin_reason == "deaf"
        first.destroy_node()
        last = ControllerNode(context=context, params_source=str(CONFIG))
        last.may_rejoin = False
        last.request_rejoin("deaf")
        assert not last.done and last.rejoin_reason is None
        last.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def test_a_controller_that_hears_nothing_from_the_plant_rejoins_and_then_answers(tmp_path: Path) -> None:
    import rclpy
    from rclpy.node import Node

    from halfcar_ros.nodes.qos import latest_only_qos

    domain = 142
    env = {
        **os.environ,
        "ROS_DOMAIN_ID": str(domain),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "PYTHONUNBUFFERED": "1",
        "HALFCAR_SUMMARY_DIR": str(tmp_path),
    }
    args = ["--ros-args", "--params-file", str(CONFIG), "-p", "sim.mode:=realtime", "-p", "sim.duration:=60.0"]
    log_path = tmp_path / "controller.log"
    context = rclpy.Context()
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    rclpy.init(context=context, domain_id=domain)
    plant = Node("plant_simulator", context=context)  # the stand-in: a state writer, no announcement yet
    states = plant.create_publisher(Float64MultiArray, STATE.name, latest_only_qos())
    commands: list[float] = []
    plant.create_subscription(
        Float64MultiArray, COMMAND.name, lambda msg: commands.append(msg.data[1]), latest_only_qos()
    )
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(plant)
    with log_path.open("wb") as log:
        proc = subprocess.Popen(
            [str(package_lib_dir() / "controller"), *args], stdout=log, stderr=subprocess.STDOUT, env=env
        )
    try:
        deadline = time.monotonic() + 60 + PROBE_TIMEOUT_S
        while b"rejoining the graph" not in log_path.read_bytes() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        text = log_path.read_text()
        assert "rejoining the graph with a new participant" in text, text
        assert "latched announcement" in text
        plant.create_publisher(String, PARAMETERS_TOPIC, latched_qos()).publish(announcement("plant_simulator"))
        k = 0
        deadline = time.monotonic() + 60
        while not commands and time.monotonic() < deadline:
            row = np.zeros(STATE.size)
            row[0], row[1] = k * 1e-3, k
            states.publish(STATE.encode(row))
            k += 1
            executor.spin_once(timeout_sec=0.005)
        assert commands, log_path.read_text()
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=60) == 0, log_path.read_text()
    finally:
        if proc.poll() is None:
            proc.kill()
        executor.shutdown()
        plant.destroy_node()
        rclpy.shutdown(context=context)
    summary = json.loads((tmp_path / "controller.summary.json").read_text())
    assert summary["rejoins"] == 1 and summary["steps_done"] > 0 and summary["exit_code"] == 0
    assert log_path.read_text().count("] [controller]: start:") == 2  # the start line of each participant
