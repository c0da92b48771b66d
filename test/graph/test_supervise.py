"""Supervision of a run: how a node's end is judged (success, failure, a hung teardown), its error line."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from halfcar_ros.core.params import load_params
from halfcar_ros.graph.busy import waited_text
from halfcar_ros.graph.processes import Proc
from halfcar_ros.graph.summary import RunRecord, write_run_summary
from halfcar_ros.graph.supervise import Progress, supervise

CONFIG = Path(__file__).resolve().parents[2] / "config" / "halfcar.yaml"


def _fake_node(
    folder: Path, name: str, reported: int | None, lines: list[str], code: int, exit_after_s: float = 0.0
) -> Proc:
    """A process that prints ``lines`` into its log, writes its summary file (exit code ``reported``,
    none if None) and exits with ``code`` (``exit_after_s`` later): the shapes of a node's end that
    supervise must judge."""
    if reported is not None:
        (folder / f"{name}.summary.json").write_text(json.dumps({"node": name, "exit_code": reported}))
    log_path = folder / f"{name}.log"
    log = log_path.open("wb")
    script = (
        f"import sys, time\nprint({chr(10).join(lines)!r}, flush=True)\ntime.sleep({exit_after_s})\nsys.exit({code})\n"
    )
    popen = subprocess.Popen([sys.executable, "-c", script], stdout=log, stderr=subprocess.STDOUT)
    return Proc(name, popen, log_path, log)


HUNG = [
    "[INFO] [1.0] [controller]: summary: steps 50, msgs in 51",
    "Timeout (0:00:10)!",
    "Thread 0x1 (most recent call first):",
]


@pytest.mark.parametrize(
    ("reported", "lines", "code", "failure"),
    [
        (0, HUNG, 1, None),  # success reported, then the watchdog's backstop: finished, with a warning
        (0, [HUNG[0], "controller: teardown did not finish within 5 s; exiting (code 0)"], 0, None),
        (1, HUNG, 1, "controller exited with code 1"),  # the node itself reported a failure
        (None, ["Traceback (most recent call last):", "RuntimeError: boom"], 1, "controller exited with code 1"),
        (0, [HUNG[0], "Traceback (most recent call last):", "RuntimeError: boom"], 1, "controller exited with code 1"),
    ],
)
def test_a_node_whose_teardown_hung_after_reporting_success_does_not_fail_the_run(
    tmp_path: Path, reported: int | None, lines: list[str], code: int, failure: str | None
) -> None:
    params = load_params(CONFIG)
    plant = _fake_node(tmp_path, "plant_simulator", 0, ["[INFO] [1.0] [plant_simulator]: summary: steps 50"], 0)
    node = _fake_node(tmp_path, "controller", reported, lines, code)
    graph = [plant, node]
    got = supervise(graph, tmp_path, Progress(0.05, quiet=True), time.monotonic(), 60.0, lambda: False)
    for p in graph:
        p.log.close()
    if failure is None:
        assert got is None
    else:
        assert got is not None and got.startswith(failure), got
    summary = write_run_summary(tmp_path, RunRecord(params, 1, False, 1.0, got), graph)
    hung = any(line.startswith(("Timeout (", "controller: teardown did not finish")) for line in lines)
    assert summary["nodes"]["controller"].get("teardown_hung", False) is hung
    assert summary["nodes"]["controller"]["process_exit_code"] == code
    assert "teardown_hung" not in summary["nodes"]["plant_simulator"]
    if hung:
        assert summary["run"]["warnings"] == [
            f"controller: its teardown hung after its summary; its watchdog ended the process (exit code {code}; "
            "see controller.log)"
        ]


@pytest.mark.parametrize(
    ("lines", "expected"),
    [
        (  # the node's ERROR line, not the summary line after it (which mentions the error too)
            [
                "[ERROR] [1.0] [plant_simulator]: lockstep timeout: no command for step 7",
                "[INFO] [1.1] [plant_simulator]: summary: steps 7, error lockstep timeout",
            ],
            0,
        ),
        (["[INFO] [1.0] [controller]: start", "Traceback (most recent call last):", "RuntimeError: boom"], 2),
        (["[INFO] [1.0] [controller]: start", "killed"], 1),
    ],
)
def test_the_error_line_of_a_failed_node(tmp_path: Path, lines: list[str], expected: int) -> None:
    proc = _fake_node(tmp_path, "node", None, lines, 1)
    proc.popen.wait(timeout=30)
    proc.log.close()
    assert proc.error_line() == lines[expected]


def test_a_node_killed_by_a_signal_is_named_as_such(tmp_path: Path) -> None:
    log_path = tmp_path / "controller.log"
    log = log_path.open("wb")
    script = "import os, signal\nprint('[INFO] [1.0] [controller]: start')\nos.kill(os.getpid(), signal.SIGKILL)\n"
    proc = Proc("controller", subprocess.Popen([sys.executable, "-c", script], stdout=log), log_path, log)
    proc.popen.wait(timeout=30)
    log.close()
    assert proc.ended() == "was killed by SIGKILL (exit code -9)"


def test_a_recorder_that_fails_fails_the_run(tmp_path: Path) -> None:
    """The recorder is not waited for, but its failure (e.g. the disk filled up) is the run's failure."""
    plant = _fake_node(tmp_path, "plant_simulator", 0, ["[INFO] [1.0] [plant_simulator]: summary: steps 50"], 0)
    recorder = _fake_node(tmp_path, "recorder", None, ["recorder: error: cannot write bag: No space left on device"], 1)
    recorder.popen.wait()
    got = supervise(
        [plant], tmp_path, Progress(0.05, quiet=True), time.monotonic(), 60.0, lambda: False, observers=[recorder]
    )
    for p in (plant, recorder):
        p.log.close()
    assert got == "recorder exited with code 1: recorder: error: cannot write bag: No space left on device"


@pytest.mark.parametrize("plant_reported", [True, False])
def test_a_node_that_fails_while_the_failed_plant_ends_names_the_plants_error(
    tmp_path: Path, plant_reported: bool
) -> None:
    """The plant has written its summary with an error (lockstep timeout) and is still ending (its teardown,
    3 s here) when the power monitor, its states gone with the plant's writer, exits 1: the run is named by
    the plant's error, the cause.  A plant still running without an error: the power monitor's is named."""
    error = "lockstep timeout: no command for step 226 on /halfcar/command (is the controller running?)"
    plant = _fake_node(
        tmp_path,
        "plant_simulator",
        1 if plant_reported else None,
        [f"[ERROR] [1.0] [plant_simulator]: {error}"],
        1,
        exit_after_s=3.0 if plant_reported else 60.0,
    )
    lost = "/halfcar/state: the plant's writer has gone after state 226; states 227..3000 never arrived"
    monitor = _fake_node(tmp_path, "power_monitor", None, [f"[ERROR] [1.0] [power_monitor]: {lost}"], 1)
    monitor.popen.wait()
    graph = [monitor, plant]
    got = supervise(graph, tmp_path, Progress(0.05, quiet=True), time.monotonic(), 60.0, lambda: False)
    plant.popen.kill()
    for p in graph:
        p.popen.wait()
        p.log.close()
    if plant_reported:
        assert got == f"plant_simulator exited with code 1: [ERROR] [1.0] [plant_simulator]: {error}"
    else:
        assert got == f"power_monitor exited with code 1: [ERROR] [1.0] [power_monitor]: {lost}"


@pytest.mark.parametrize("far", [True, False])
def test_a_far_side_process_the_end_did_not_reach_is_left_to_stop_with_a_notice(tmp_path: Path, far: bool) -> None:
    """Two hosts: a controller across the link still running after the grace is run_graph's to stop, with a
    line saying so; any other process still running then fails the run, naming it."""
    plant = _fake_node(tmp_path, "plant_simulator", 0, ["[INFO] [1.0] [plant_simulator]: summary: steps 50"], 0)
    log_path = tmp_path / "controller.log"
    log = log_path.open("wb")
    waiting = Proc("controller", subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"]), log_path, log)
    notices: list[str] = []
    try:
        got = supervise(
            [plant, waiting], tmp_path, Progress(0.05, quiet=True), time.monotonic(), 60.0, lambda: False,
            far_side=[waiting] if far else [], notices=notices, finish_grace_s=0.3,
        )  # fmt: skip
        assert waiting.poll() is None  # supervise leaves the stopping to run_graph
    finally:
        waiting.popen.kill()
        waiting.popen.wait()
        for p in (plant, waiting):
            p.log.close()
    if far:
        assert got is None
        assert notices == [
            "controller, across the link, had not stopped 0.3 s after the plant finished: the run's end did not "
            "reach it over the link; run_graph stopped it (SIGINT)"
        ]
    else:
        assert got == "the plant finished but controller did not stop within 0.3 s" and notices == []


def test_a_node_still_working_when_the_grace_ends_is_waited_for_with_a_notice(tmp_path: Path) -> None:
    """On a machine that did not keep up, the power monitor still answers received states after the grace: the
    run waits for it (its CPU time grows) and says so, instead of failing and losing its rows."""
    plant = _fake_node(tmp_path, "plant_simulator", 0, ["[INFO] [1.0] [plant_simulator]: summary: steps 50"], 0)
    (tmp_path / "power_monitor.summary.json").write_text(json.dumps({"node": "power_monitor", "exit_code": 0}))
    log_path = tmp_path / "power_monitor.log"
    log = log_path.open("wb")
    script = "import time\nuntil = time.monotonic() + 6.0\nwhile time.monotonic() < until:\n    pass\n"
    working = Proc("power_monitor", subprocess.Popen([sys.executable, "-c", script]), log_path, log)
    notices: list[str] = []
    started = time.monotonic()
    try:
        got = supervise(
            [plant, working], tmp_path, Progress(0.05, quiet=True), started, 60.0, lambda: False,
            notices=notices, finish_grace_s=2.0,  # the busy watch's looks (every 50 ms) outlast a host's stall
        )  # fmt: skip
    finally:
        working.popen.kill()
        working.popen.wait()
        for p in (plant, working):
            p.log.close()
    assert got is None
    assert working.popen.returncode == 0  # it finished by itself
    assert len(notices) == 1 and notices[0].startswith("power_monitor ended "), notices
    expected = waited_text(["power_monitor"], 0.0, "the plant finished", 2.0)
    assert notices[0].endswith(expected.split(" s after ", 1)[1])
