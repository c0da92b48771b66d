"""Realtime faults across processes: the controller killed mid-run and started again.

The plant must fall back to passive (u = 0) within ``sim.command_timeout``, keep running, report
the fault window, and close the loop again once a new controller answers (its estimates restart
from ``controller.M_hat_0``/``I_hat_0``: the controller process keeps no state across a restart).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

from halfcar_ros.graph.processes import package_lib_dir

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config" / "halfcar.yaml"
#: The plant's run is long enough for any start-up of the restarted controller (1-4 s on a calm machine,
#: over 16 s beside two CPU hogs on a throttled VM); the test stops the graph with SIGINT once the loop has
#: closed again.
ARGS = ["--ros-args", "--params-file", str(CONFIG), "-p", "sim.mode:=realtime", "-p", "sim.duration:=90.0"]
#: How long the restarted controller may take to close the loop [s].
RECONNECT_TIMEOUT_S = 75.0


def test_controller_killed_and_restarted_in_realtime(tmp_path: Path) -> None:
    env = {
        **os.environ,
        "ROS_DOMAIN_ID": "88",
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "PYTHONUNBUFFERED": "1",
        "HALFCAR_SUMMARY_DIR": str(tmp_path),
    }
    lib = package_lib_dir()
    logs = {}

    def start(name: str, tag: str) -> subprocess.Popen[bytes]:
        logs[tag] = (tmp_path / f"{tag}.log").open("wb")
        return subprocess.Popen([str(lib / name), *ARGS], stdout=logs[tag], stderr=subprocess.STDOUT, env=env)

    procs = {name: start(name, name) for name in ("power_monitor", "road_profile", "controller", "plant_simulator")}
    plant_log = tmp_path / "plant_simulator.log"
    try:
        deadline = time.monotonic() + 180
        while b"starting" not in plant_log.read_bytes() and time.monotonic() < deadline:
            time.sleep(0.05)
        started = time.monotonic()
        assert b"starting" in plant_log.read_bytes(), plant_log.read_text()
        time.sleep(2.5)
        procs["controller"].send_signal(signal.SIGKILL)
        killed_at = time.monotonic() - started
        seen = len(plant_log.read_bytes())  # the plant's log from the kill on
        procs["controller"].wait(timeout=10)
        time.sleep(1.5)
        restarted_at = time.monotonic() - started
        procs["controller_2"] = start("controller", "controller_2")
        deadline = time.monotonic() + RECONNECT_TIMEOUT_S
        while b"command back" not in plant_log.read_bytes()[seen:] and time.monotonic() < deadline:
            time.sleep(0.05)
        restarted_log = tmp_path / "controller_2.log"
        assert b"command back" in plant_log.read_bytes()[seen:], plant_log.read_text() + restarted_log.read_text()
        time.sleep(0.5)  # the loop closed for a while
        for name in ("plant_simulator", "power_monitor", "road_profile", "controller_2"):
            procs[name].send_signal(signal.SIGINT)
        for name in ("plant_simulator", "power_monitor", "road_profile", "controller_2"):
            assert procs[name].wait(timeout=60) == 0, (tmp_path / f"{name}.log").read_text()
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
        for log in logs.values():
            log.close()
    plant = json.loads((tmp_path / "plant_simulator.summary.json").read_text())
    windows = plant["fallback_windows"]
    # one fallback window covers the outage: it starts within command_timeout (+ scheduling slack)
    # after the kill and lasts at least until the new controller could have answered
    outage = [w for w in windows if w[0] <= killed_at + 0.5 and w[1] >= restarted_at - 0.2]
    assert outage, (killed_at, restarted_at, windows)
    assert plant["fallback_steps"] >= 1000 * (restarted_at - killed_at - 0.6)
    assert plant["t_end"] > outage[0][1] and plant["steps_done"] > 0  # kept running through the fault, and past it
    # the loop closed again: the restarted controller answered states and the plant applied them (how many
    # is its start-up's time: 195 steps beside two hogs on a throttled VM)
    second = json.loads((tmp_path / "controller.summary.json").read_text())  # written by the second one
    assert second["exit_code"] == 0 and second["steps_done"] > 0
    assert "passive fallback" in plant_log.read_text() and "command back" in plant_log.read_text()
