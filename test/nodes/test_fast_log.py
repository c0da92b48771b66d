"""Logging from the hot path through rcutils, with the logger's level."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

CONFIG = str(Path(__file__).resolve().parents[2] / "config" / "halfcar.yaml")


def test_fast_logger_writes_through_rcutils_and_honours_the_level() -> None:
    """``fast_logger`` (rcutils directly, not rclpy's frame-inspecting logger) prints like the node's logger."""

    pytest.importorskip("rclpy")
    script = (
        "import os, rclpy\n"
        "from rclpy.logging import LoggingSeverity\n"
        "from halfcar_ros.nodes.fast_log import fast_logger\n"
        "ctx = rclpy.Context(); rclpy.init(context=ctx, domain_id=92)\n"
        "node = rclpy.create_node('fastlog_test', context=ctx)\n"
        "emit = fast_logger(node.get_logger())\n"
        "emit('info', 'first line')\n"
        "node.get_logger().set_level(LoggingSeverity.WARN)\n"
        "emit('info', 'below the level')\n"
        "emit('warning', 'a warning')\n"
        "emit('error', 'an error')\n"
        "node.destroy_node(); rclpy.shutdown(context=ctx)\n"
    )
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "OFF", "RCUTILS_COLORIZED_OUTPUT": "0"}
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=60)
    assert result.returncode == 0, result.stderr
    lines = [ln for ln in (result.stdout + result.stderr).splitlines() if "[fastlog_test]" in ln]
    assert [(ln.split("]")[0], ln.split(": ", 1)[1]) for ln in lines] == [
        ("[INFO", "first line"),
        ("[WARN", "a warning"),
        ("[ERROR", "an error"),
    ], lines
