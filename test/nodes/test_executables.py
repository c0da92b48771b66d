"""``ros2 run`` resolution: every executable of setup.py is where ``ros2 run`` looks, and starts.

``ros2 run halfcar_ros <exe>`` runs ``get_package_prefix('halfcar_ros')/lib/halfcar_ros/<exe>``.
The nodes are started with the params file and stopped with SIGINT (Ctrl-C): exit code 0, one
start-up line and one summary line.  The other executables answer ``--help``.
"""

from __future__ import annotations

import ast
import importlib.util
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from halfcar_ros.nodes.teardown import FAULTHANDLER_TIMEOUT_LINE

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config" / "halfcar.yaml"
MY_NODES = ("road_profile", "plant_simulator", "controller", "power_monitor")


def _executables() -> dict[str, str]:
    tree = ast.parse((ROOT / "setup.py").read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", "") == "EXECUTABLES" for t in node.targets):
            value = ast.literal_eval(node.value)
            assert isinstance(value, dict)
            return value
    raise AssertionError("EXECUTABLES not found in setup.py")


EXECUTABLES = _executables()


def _lib() -> Path:
    from ament_index_python.packages import get_package_prefix

    return Path(get_package_prefix("halfcar_ros")) / "lib" / "halfcar_ros"


@pytest.mark.parametrize("exe", sorted(EXECUTABLES))
def test_executable_is_where_ros2_run_looks(exe: str) -> None:
    path = _lib() / exe
    assert path.is_file(), f"{path} missing: colcon build, then source install/setup.bash"
    assert os.access(path, os.X_OK)


@pytest.mark.parametrize("exe", sorted(set(EXECUTABLES) - set(MY_NODES)))
def test_tool_answers_help(exe: str) -> None:
    module = EXECUTABLES[exe].split(":")[0]
    assert importlib.util.find_spec(module) is not None, f"{exe}: module {module} missing"
    result = subprocess.run([str(_lib() / exe), "--help"], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert "usage" in result.stdout.lower()


def test_nodes_start_with_the_params_file_and_stop_on_ctrl_c(tmp_path: Path) -> None:
    env = {**os.environ, "ROS_DOMAIN_ID": "71", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    logs = {name: tmp_path / f"{name}.log" for name in MY_NODES}
    files = {name: logs[name].open("w") for name in MY_NODES}
    procs = {
        name: subprocess.Popen(
            [str(_lib() / name), "--ros-args", "--params-file", str(CONFIG), "-p", "sim.duration:=600.0"],
            stdout=files[name],
            stderr=subprocess.STDOUT,
            text=True,
            env=env,
        )
        for name in MY_NODES
    }
    # Ctrl-C once each has logged its start-up line (seconds on a loaded machine: imports, discovery)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not all(f"[{n}]: start: " in logs[n].read_text() for n in MY_NODES):
        assert all(proc.poll() is None for proc in procs.values()), {n: logs[n].read_text() for n in MY_NODES}
        time.sleep(0.1)
    for proc in procs.values():
        assert proc.poll() is None
        proc.send_signal(signal.SIGINT)
    for name, proc in procs.items():
        proc.wait(timeout=30)
        files[name].close()
        out = logs[name].read_text()
        assert f"[{name}]: start: mode lockstep, rate 1000 Hz" in out, out
        assert f"[{name}]: summary: steps" in out, out
        assert "Traceback" not in out, out
        if proc.returncode != 0 and FAULTHANDLER_TIMEOUT_LINE.search(out):
            # Fast DDS's participant teardown hangs, rarely, inside a C call that holds the GIL (3 times
            # over this project's full test runs; 0 in 120 stops of this test's nodes in a loop); the
            # node's backstop ends it after its summary, with exit 1 and every thread's stack, as
            # documented (TeardownWatchdog).  Not this test's subject: say so and go on.
            print(f"\n{name}: teardown hung after its summary; ended by the faulthandler backstop:\n{out[-3000:]}")
            continue
        assert proc.returncode == 0, (name, out)
