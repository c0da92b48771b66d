"""Parameter errors: every node, started as ``ros2 run`` starts it, rejects a bad params file with
exit code 2 and ONE line on stderr naming the file, the parameter and what is allowed."""

from __future__ import annotations

import os
import re
import subprocess
from pathlib import Path

import pytest

from halfcar_ros.graph.processes import package_lib_dir

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config" / "halfcar.yaml"
NODES = ("road_profile", "plant_simulator", "controller", "power_monitor")
# (case, line of the seed file to change, replacement, parameter, what the message must say is allowed)
CASES = {
    "wrong_type": ("      M: 1100.0", "      M: 1100", "vehicle.M", "write 1100.0"),
    "out_of_range": (
        "      rate_hz: 1000.0",
        "      rate_hz: -5.0",
        "sim.rate_hz",
        "allowed: a floating-point number in",
    ),
    "unknown_enum": ("      type: sine", "      type: sinus", "road.type", "allowed: one of sine, bump"),
}


def _env(domain: int) -> dict[str, str]:
    return {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}


@pytest.fixture(scope="module")
def bad_files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("bad_params")
    text = CONFIG.read_text()
    out = {}
    for case, (old, new, _, _) in CASES.items():
        assert text.count(old + "\n") == 1, old
        path = folder / f"{case}.yaml"
        path.write_text(text.replace(old + "\n", new + "\n"))
        out[case] = path
    return out


def test_every_node_rejects_each_bad_value_with_exit_2_and_one_line(bad_files: dict[str, Path]) -> None:
    lib = package_lib_dir()
    procs = {}
    for node in NODES:
        for case, path in bad_files.items():
            procs[(node, case)] = subprocess.Popen(
                [str(lib / node), "--ros-args", "--params-file", str(path)],
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
                env=_env(70),
            )
    for (node, case), proc in procs.items():
        out, err = proc.communicate(timeout=300)
        _, _, param, allowed = CASES[case]
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert proc.returncode == 2, (node, case, proc.returncode, err)
        assert len(lines) == 1, (node, case, err)
        line = lines[0]
        assert str(bad_files[case]) in line, line
        assert f"'{param}'" in line, line
        assert allowed in line, line
        assert "Traceback" not in err and out == ""


@pytest.mark.parametrize(
    ("node", "args", "pattern"),
    [
        ("controller", ["-p", "controller.algorithm:=compsite"], r"'controller.algorithm'.*allowed: one of passive"),
        ("controller", ["-p", "algorithm:=composite"], r"'algorithm': unknown parameter; did you mean 'controller.al"),
        ("plant_simulator", ["-p", "sim.duration:=3"], r"parameter 'sim.duration'.*write 3.0"),
        ("road_profile", ["-p", "road.speeed:=20.0"], r"unknown parameter; did you mean 'road.speed'"),
        ("plant_simulator", ["-p", "clock_publish_every:=0"], r"parameter 'clock_publish_every'.*allowed: an integer"),
    ],
)
def test_command_line_overrides_are_checked_too(node: str, args: list[str], pattern: str) -> None:
    result = subprocess.run(
        [str(package_lib_dir() / node), "--ros-args", "--params-file", str(CONFIG), *args],
        capture_output=True,
        text=True,
        env=_env(70),
        timeout=300,
    )
    assert result.returncode == 2, result.stderr
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert re.search(pattern, result.stderr), result.stderr


MORE_CASES = {
    "missing_file": (None, "params file not found"),
    "malformed_yaml": ("/**:\n  ros__parameters:\n    sim: {rate_hz: [1.0\n", "malformed YAML"),
    "typo": ("/**:\n  ros__parameters:\n    sim:\n      rate_hx: 500.0\n", "did you mean 'sim.rate_hz'"),
    "nan": ("/**:\n  ros__parameters:\n    vehicle:\n      M: .nan\n", "'vehicle.M'"),
    "inverted_bounds": (
        "/**:\n  ros__parameters:\n    controller:\n      M_min: 1600.0\n",
        "'controller.M_min'",
    ),
    "estimate_outside_bounds": (
        "/**:\n  ros__parameters:\n    controller:\n      M_hat_0: 2000.0\n",
        "'controller.M_hat_0'",
    ),
    "unknown_section": ("plant_simulatr:\n  ros__parameters:\n    sim: {rate_hz: 500.0}\n", "did you mean"),
}


def test_more_bad_inputs_give_exit_2_and_one_line(tmp_path: Path) -> None:
    procs = {}
    for case, (text, _) in MORE_CASES.items():
        path = tmp_path / f"{case}.yaml"
        if text is not None:
            path.write_text(text)
        node = NODES[len(procs) % len(NODES)]
        procs[case] = (
            path,
            subprocess.Popen(
                [str(package_lib_dir() / node), "--ros-args", "--params-file", str(path)],
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
                env=_env(70),
            ),
        )
    for case, (path, proc) in procs.items():
        _, err = proc.communicate(timeout=300)
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert proc.returncode == 2, (case, err)
        assert len(lines) == 1, (case, err)
        assert str(path) in lines[0] and MORE_CASES[case][1] in lines[0], (case, lines[0])
