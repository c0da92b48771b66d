"""``run_graph --controller external``: the option, the QoS that cannot match, the wait and its failure."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import pytest

from halfcar_ros.graph.controller_watch import mismatch
from halfcar_ros.graph.external import CONTRACT_SUMMARY, split_controller
from halfcar_ros.graph.processes import package_lib_dir
from halfcar_ros.nodes.context import ros_context

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config" / "halfcar.yaml"


def _run_graph(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(package_lib_dir() / "run_graph"), "--params", str(CONFIG), *args],
        capture_output=True, text=True, timeout=timeout,
    )  # fmt: skip


@pytest.mark.parametrize(
    ("text", "expected"),
    [("composite", ("composite", None)), ("skyhook", ("skyhook", None)), ("external", (None, "")),
     ("external:my_ctrl", (None, "my_ctrl")), ("externa", (None, None)), ("external:", (None, None)),
     ("external:a/b", (None, None))],
)  # fmt: skip
def test_controller_option(text: str, expected: tuple[str | None, str | None]) -> None:
    assert split_controller(text) == expected


def test_the_contract_summary_is_the_docs_own_paragraph() -> None:
    assert CONTRACT_SUMMARY in (ROOT / "doc" / "external-controller.md").read_text()


def test_the_qos_combinations_that_cannot_match_the_plant() -> None:
    """Against the plant's reader of /halfcar/command and its writer of /halfcar/state (both modes)."""
    from rclpy.duration import Duration
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from halfcar_ros.nodes.qos import qos_for

    def profile(reliability: ReliabilityPolicy, durability: DurabilityPolicy, **kw: object) -> QoSProfile:
        return QoSProfile(depth=10, reliability=reliability, durability=durability, **kw)

    reliable, best_effort = ReliabilityPolicy.RELIABLE, ReliabilityPolicy.BEST_EFFORT
    latched, volatile = DurabilityPolicy.TRANSIENT_LOCAL, DurabilityPolicy.VOLATILE
    for mode in ("lockstep", "realtime"):
        plant = qos_for(mode)
        # a command writer: only reliable + transient local is served by the plant's reader
        assert mismatch(profile(reliable, latched), plant) is None
        volatile_text = "the writer is VOLATILE, the reader requests TRANSIENT_LOCAL"
        assert mismatch(profile(reliable, volatile), plant) == volatile_text
        best_effort_text = "the writer is BEST_EFFORT, the reader requests RELIABLE"
        assert mismatch(profile(best_effort, latched), plant) == best_effort_text
        # a state reader: anything but a deadline the plant does not promise
        for reader in (profile(reliable, volatile), profile(best_effort, volatile), profile(reliable, latched)):
            assert mismatch(plant, reader) is None
        timed = profile(reliable, volatile, deadline=Duration(seconds=0.01))
        assert "deadline" in (mismatch(plant, timed) or "")


def test_bad_external_options_are_one_line_and_exit_2(tmp_path: Path) -> None:
    for args, text in (
        (["--controller", "externa"], "invalid choice: 'externa'"),
        (["--controller", "external", "--kill", "controller@1"], "--kill controller@1: allowed"),
        (["--controller", "external", "-p", "controller:controller.k_1:=2.0"], "the controller is external"),
        (["--controller", "external", "--two-hosts"], "the second host runs the graph's own controller"),
    ):
        result = _run_graph(*args, "--out", str(tmp_path / "x"), timeout=60)
        lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
        assert result.returncode == 2 and len(lines) == 1 and text in lines[0], result.stderr
        assert not (tmp_path / "x").exists()


def test_without_a_matching_controller_the_run_fails_naming_the_mismatch(tmp_path: Path) -> None:
    """A node publishing /halfcar/command VOLATILE (rclpy's default) never matches the plant: run_graph says
    so while it waits and in its error, and starts no plant."""
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray

    domain = 167
    context = ros_context(domain)
    node = rclpy.create_node("volatile_ctrl", context=context)
    volatile = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
    node.create_publisher(Float64MultiArray, "/halfcar/command", volatile)
    try:
        started = time.monotonic()
        result = _run_graph("--controller", "external", "--out", str(tmp_path / "run"), "--domain-id", str(domain),
                            "--no-record", "--timeout", "8")  # fmt: skip
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
    assert result.returncode == 1, result.stdout + result.stderr
    assert time.monotonic() - started >= 8.0
    error = [ln for ln in result.stderr.splitlines() if ln.startswith("run_graph: error:")]
    assert len(error) == 1 and "no external controller matched" in error[0], result.stderr
    assert "node /volatile_ctrl publishes /halfcar/command" in error[0]
    assert "the writer is VOLATILE, the reader requests TRANSIENT_LOCAL" in error[0]
    assert "plant_simulator" not in result.stdout  # never started
    assert not (tmp_path / "run" / "plant_simulator.log").exists()
