"""The whole test session runs on halfcar_ros's DDS profile, as every node process does.

Fast DDS reads its XML profiles once per process, at the first ``rclpy.init``: the tests that
start nodes in this process (the in-process graph, the recorder, observers) would otherwise get
Fast DDS's defaults, e.g. histories capped at 5000 samples (see halfcar_ros/nodes/middleware.py).
Processes the tests start inherit the variable; the nodes would set it themselves anyway.
Also the ``start_nodes`` fixture (node executables as processes, with their logs).
"""

from __future__ import annotations

import subprocess
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

import pytest

from halfcar_ros.nodes.middleware import use_halfcar_dds_profile

use_halfcar_dds_profile()


@pytest.fixture
def start_nodes(tmp_path: Path) -> Iterator[Callable[[dict[str, list[str]], dict[str, str]], dict[str, Any]]]:
    """``start_nodes({name: command}, env)``: start processes, each writing ``tmp_path/<name>.log``.

    Whatever is still running at the end of the test is killed; the logs are closed.
    """
    started: list[tuple[subprocess.Popen[bytes], IO[bytes]]] = []

    def start(commands: dict[str, list[str]], env: dict[str, str]) -> dict[str, Any]:
        procs: dict[str, Any] = {}
        for name, command in commands.items():
            log = (tmp_path / f"{name}.log").open("wb")
            procs[name] = subprocess.Popen(command, env=env, stdout=log, stderr=subprocess.STDOUT)
            started.append((procs[name], log))
        return procs

    yield start
    for proc, log in started:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        log.close()
