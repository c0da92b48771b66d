"""run_graph: every node its own process (as ``ros2 run`` starts it), lockstep equality, realtime, errors."""

from __future__ import annotations

import json
import os
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from halfcar_ros.core.params import load_params
from halfcar_ros.core.simulation import simulate
from halfcar_ros.graph.processes import package_lib_dir
from halfcar_ros.nodes.context import ros_context
from halfcar_ros.nodes.local_params import AUTO_CPU_BY_NODE, NODE_LOCAL
from halfcar_ros.topics import STATE

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config" / "halfcar.yaml"


def _run_graph() -> list[str]:
    return [str(package_lib_dir() / "run_graph")]


def test_multiprocess_lockstep_equals_offline_simulation(tmp_path: Path) -> None:
    """A subscriber in this process (same domain) sees exactly the offline run's states."""
    import rclpy

    from halfcar_ros.nodes.inprocess import Collector

    domain = 81
    context = ros_context(domain)
    collector = Collector(context, "lockstep", [STATE.name], name="test_observer")
    out = tmp_path / "run"
    try:
        proc = subprocess.Popen(
            [
                *_run_graph(),
                "--params", str(CONFIG), "--controller", "composite", "--mode", "lockstep", "--duration", "2",
                "--out", str(out), "--domain-id", str(domain), "--no-record", "--extra-subscribers", "1", "--quiet",
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )  # fmt: skip
        deadline = time.monotonic() + 120
        while proc.poll() is None and time.monotonic() < deadline:
            collector.take()
            time.sleep(0.01)
        stdout, stderr = proc.communicate(timeout=30)
        drain = time.monotonic() + 3
        while len(collector.rows[STATE.name]) < 2001 and time.monotonic() < drain:
            collector.take()
            time.sleep(0.01)
    finally:
        collector.node.destroy_node()
        rclpy.shutdown(context=context)
    assert proc.returncode == 0, stdout + stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["run"]["ok"] is True
    for name in ("road_profile", "plant_simulator", "controller", "power_monitor"):
        assert summary["nodes"][name]["exit_code"] == 0
        assert summary["nodes"][name]["rejected"] == 0
        assert (out / f"{name}.log").is_file()
    if "ROS_LOG_DIR" not in os.environ:  # rcl's log files stay with the run, not in ~/.ros/log
        assert len(list((out / "ros").glob("*.log"))) >= 4  # one per node process
    assert summary["nodes"]["plant_simulator"]["steps_done"] == 2000
    # /clock every clock_publish_every steps (0, 25, .., 2000 by default; + one per 50 ms the plant
    # waited for a road row, which a loaded machine may cause): the road kept ahead from it alone
    every = {spec.name: spec for spec in NODE_LOCAL["plant_simulator"]}["clock_publish_every"].default
    assert isinstance(every, int) and every > 1
    assert 2000 // every + 1 <= summary["nodes"]["plant_simulator"]["published"]["/clock"] < 2000 // every + 100
    reference = simulate(load_params(CONFIG, overrides={"sim.duration": 2.0, "controller.algorithm": "composite"}))
    got = collector.array(STATE.name)
    assert got.shape == (2001, STATE.size)
    np.testing.assert_array_equal(got[:, 1], np.arange(2001))
    np.testing.assert_allclose(got, reference.topics[STATE.name], rtol=0.0, atol=1e-9)


def test_realtime_5s_at_1khz_completes_and_reports_timing(tmp_path: Path) -> None:
    out = tmp_path / "rt"
    result = subprocess.run(
        [
            *_run_graph(),
            "--params", str(CONFIG), "--controller", "composite", "--mode", "realtime", "--duration", "5",
            "--out", str(out), "--domain-id", "82", "--no-record", "--quiet", "-p", "cpu_affinity:=auto",
        ],
        capture_output=True,
        text=True,
        timeout=180,
    )  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    plant = json.loads((out / "summary.json").read_text())["nodes"]["plant_simulator"]
    assert plant["steps_done"] == 5000
    for key in ("deadline_misses", "command_age_p50_ms", "command_age_p99_ms", "command_age_max_ms",
                "period_error_p99_ms", "fallback_steps"):  # fmt: skip
        assert key in plant, key
    # the closed loop ran: commands arrived (how fresh they were is for the benchmark, not a test)
    assert plant["msgs_in"] > 0 and plant["fallback_steps"] < 5000
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) >= 2:  # each process pinned as local_params.AUTO_CPU_BY_NODE says
        nodes = json.loads((out / "summary.json").read_text())["nodes"]
        for name, side in AUTO_CPU_BY_NODE.items():
            if name in nodes:
                assert nodes[name]["scheduling"].endswith(f"CPU {cpus[-1 - side]}"), (name, nodes[name])
    print(
        f"\nrealtime 5 s @ 1 kHz: period error p50 {plant['period_error_p50_ms']:.3f} ms, "
        f"p99 {plant['period_error_p99_ms']:.3f} ms, max {plant['period_error_max_ms']:.3f} ms; "
        f"deadline misses {plant['deadline_misses']}; command age p50 {plant['command_age_p50_ms']:.2f} ms, "
        f"p99 {plant['command_age_p99_ms']:.2f} ms; fallback steps {plant['fallback_steps']}"
    )


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_a_run_shorter_than_the_road_lead_completes(tmp_path: Path, mode: str) -> None:
    """50 steps: road_profile has every row out at once and must stay until the plant has them."""
    out = tmp_path / mode
    result = subprocess.run(
        [
            *_run_graph(),
            "--params", str(CONFIG), "--controller", "composite", "--mode", mode, "--duration", "0.05",
            "--out", str(out), "--domain-id", "83" if mode == "lockstep" else "84", "--no-record", "--quiet",
            "-p", "plant_simulator:clock_publish_every:=1",  # NODE:NAME:=VALUE: that node only
        ],
        capture_output=True,
        text=True,
        timeout=180,
    )  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    nodes = json.loads((out / "summary.json").read_text())["nodes"]
    assert nodes["plant_simulator"]["steps_done"] == 50
    assert nodes["road_profile"]["rows_published"] == 51
    assert nodes["plant_simulator"]["published"].get("/clock", 0) == 51  # road_profile paces on it in both modes


def test_existing_output_folder_is_an_error(tmp_path: Path) -> None:
    result = subprocess.run(
        [*_run_graph(), "--params", str(CONFIG), "--out", str(tmp_path), "--no-record"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2
    assert "already exists" in result.stderr and len(result.stderr.strip().splitlines()) == 1


def test_bad_params_file_is_one_line_and_exit_2_before_any_node_starts(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(CONFIG.read_text().replace("      u_max: 3000.0\n", "      u_max: -1.0\n"))
    out = tmp_path / "never"
    result = subprocess.run(
        [*_run_graph(), "--params", str(bad), "--out", str(out), "--no-record"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "vehicle.u_max" in lines[0] and str(bad) in lines[0] and "allowed" in lines[0]
    assert not out.exists()


@pytest.mark.parametrize(
    "option",
    [
        ["--controller", "compsite"],
        ["--mode", "fast"],
        ["--fifo-priority", "100"],
        ["--domain-id", "300"],
        ["-p", "plant_simulator:clock_publish_every:=0"],  # a node's own parameter, checked for that node
        ["-p", "plantsim:clock_publish_every:=1"],  # no such node
        ["--timeout", "-5"],
        ["--timeout", "nan"],
        ["--extra-subscribers", "-4"],
        ["-p", "controller:controller.algorithm:="],  # rcl would reject an empty value in the node, after the start
        ["-p", "recorder:compression:=gzip"],  # the recorder's own parameters are checked before it starts
        ["-p", "recorder:flush_intervall:=1.0"],
    ],
)
def test_bad_choices_are_rejected(tmp_path: Path, option: list[str]) -> None:
    result = subprocess.run(
        [*_run_graph(), "--params", str(CONFIG), "--out", str(tmp_path / "x"), *option],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1 and option[0] in result.stderr, result.stderr
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("processes", ["separate", "composed"])
def test_recorded_lockstep_run_equals_offline_simulation(tmp_path: Path, processes: str) -> None:
    """With the recorder: the bag (read back by the bag reader) holds exactly the offline run.

    With two node-specific overrides (the plant's mass, the controller's initial estimate), which the
    recorder is not given: the offline run with both equals the graph, and analysis takes each
    from the node that ran with it (``/halfcar/parameters``), not from the recorder's parameters.
    The same with the four nodes composed in one process (``--composed``): each still gets its own.
    """
    from halfcar_ros.analysis.runs import load_run
    from halfcar_ros.bag.reader import load_bag
    from halfcar_ros.topics import COMMAND, CONTROLLER_STATE, PARAMETERS_TOPIC, POWER, ROAD

    out = tmp_path / "bag"
    result = subprocess.run(
        [
            *_run_graph(),
            "--params", str(CONFIG), "--controller", "conventional", "--mode", "lockstep", "--duration", "1",
            "--out", str(out), "--domain-id", "83" if processes == "separate" else "85", "--record", "--quiet",
            "-p", "plant_simulator:vehicle.M:=1300.0", "-p", "controller:controller.M_hat_0:=1200.0",
            *(["--composed"] if processes == "composed" else []),
        ],
        capture_output=True,
        text=True,
        timeout=180,
    )  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    assert (out / "metadata.yaml").is_file() and (out / "logs" / "summary.json").is_file()
    bag = load_bag(out)
    overrides = {"sim.duration": 1.0, "controller.algorithm": "conventional", "vehicle.M": 1300.0}
    reference = simulate(load_params(CONFIG, overrides={**overrides, "controller.M_hat_0": 1200.0}))
    for layout in (ROAD, STATE, COMMAND, CONTROLLER_STATE, POWER):
        got = bag.rows[layout.name]
        want = reference.topics[layout.name]
        assert got.shape == want.shape, layout.name
        np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-9, err_msg=layout.name)
    announced = [json.loads(text) for text in bag.topics[PARAMETERS_TOPIC]["data"]]
    assert sorted(body["node"] for body in announced) == [
        "controller",
        "plant_simulator",
        "power_monitor",
        "road_profile",
    ]
    run = load_run(out)
    assert run.params.vehicle.M == 1300.0 and run.params.controller.M_hat_0 == 1200.0
    assert run.controller == "conventional"
    assert any("recorder's parameters differ" in note and "vehicle.M" in note for note in run.notes), run.notes
    assert any(note.startswith("controller ran with other parameters") for note in run.notes), run.notes
    summary = json.loads((out / "logs" / "summary.json").read_text())
    assert summary["run"]["recording"]["complete"] is True
    cpu = summary["run"]["cpu"]
    processes_seen = (
        {"graph_container", "recorder"}
        if processes == "composed"
        else {"plant_simulator", "controller", "road_profile", "power_monitor", "recorder"}
    )
    assert set(cpu["by_process"]) == processes_seen and cpu["cores"] > 0 and cpu["per_step_us"] > 0


def test_stall_probe_attributes_a_machine_stall_to_the_misses_it_caused(tmp_path: Path, machine_stall: Any) -> None:
    """Both CPUs held at SCHED_FIFO 99 for 40 ms, 1 s into a realtime run: the plant misses the ticks
    due meanwhile, in one episode, and the probes of both CPUs saw the stall that caused it.  At
    250 Hz: on a slow VM a 1 kHz graph misses ticks every few ms by itself, and those episodes run
    into the stall's."""
    out = tmp_path / "rt"
    rate = 250
    proc = subprocess.Popen(
        [
            *_run_graph(),
            "--params", str(CONFIG), "--controller", "composite", "--mode", "realtime", "--duration", "6",
            "--out", str(out), "--domain-id", "85", "--no-record", "--stall-probe",
            "-p", f"sim.rate_hz:={rate}.0", "-p", "sim.command_timeout:=0.05",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    try:
        log = out / "plant_simulator.log"
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not (log.is_file() and "; starting" in log.read_text()):
            time.sleep(0.02)
        at = machine_stall(sorted(os.sched_getaffinity(0)), 1.0, 0.040)
        stdout, stderr = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:  # run_graph's children get SIGTERM when it dies (PR_SET_PDEATHSIG)
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, stdout + stderr
    summary = json.loads((out / "summary.json").read_text())
    stalls = summary["machine_stalls"]
    plant = summary["nodes"]["plant_simulator"]
    hit = [w for w in plant["deadline_miss_windows"] if w["perf_from"] <= at + 0.040 and w["perf_to"] >= at]
    assert len(hit) == 1 and hit[0]["misses"] >= 0.040 * rate - 2, plant["deadline_miss_windows"]
    assert hit[0]["at_s"] == pytest.approx(hit[0]["tick"] / rate, abs=1e-6)  # steps from the first, on schedule
    assert stalls["misses_in_machine_stalls"] >= hit[0]["misses"]
    assert stalls["misses"] == plant["deadline_misses"] and stalls["plant_summary"] is True
    assert len(stalls["probes"]) == len(os.sched_getaffinity(0))
    assert all(p["gap_max_ms"] >= 35.0 for p in stalls["probes"]), stalls["probes"]
    # The share of the loop inside some CPU's gap, recomputed on a 10 us grid from the probes' own
    # records: it holds the 40 ms stall, whatever else the host took on a noisy VM.
    loop = (plant["loop_perf_from"], plant["loop_perf_to"])
    grid = np.arange(loop[0], loop[1], 1e-5)
    covered = np.zeros(grid.shape, dtype=bool)
    for path in out.glob("stall_probe.cpu*.json"):
        for a, b in json.loads(path.read_text())["gaps"]:
            covered |= (grid >= a) & (grid <= b)
    assert stalls["probe_gap_coverage"] == pytest.approx(covered.mean(), abs=1e-4)
    assert 0.035 <= stalls["probe_gap_coverage"] * (loop[1] - loop[0]) and stalls["probe_gap_coverage"] < 1.0
    assert "[run_graph] stall probe: " in stdout and "during a machine stall" in stdout
    assert sorted(p.name for p in out.glob("stall_probe.cpu*.json")) == [
        f"stall_probe.cpu{c}.json" for c in sorted(os.sched_getaffinity(0))
    ]


def test_stall_probe_is_refused_in_lockstep(tmp_path: Path) -> None:
    result = subprocess.run(
        [*_run_graph(), "--params", str(CONFIG), "--mode", "lockstep", "--out", str(tmp_path / "x"), "--stall-probe"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2
    assert result.stderr.strip() == (
        "run_graph: error: --stall-probe: allowed in realtime runs only (a lockstep run has no deadlines)"
    )
    assert not (tmp_path / "x").exists()
    top = subprocess.run(
        [*_run_graph(), "--params", str(CONFIG), "--mode", "realtime", "--out", str(tmp_path / "y"), "--stall-probe",
         "--fifo-priority", "99"],
        capture_output=True,
        text=True,
        timeout=60,
    )  # fmt: skip
    assert top.returncode == 2
    assert "--fifo-priority 99 with --stall-probe: allowed: below 99" in top.stderr
    assert not (tmp_path / "y").exists()


def test_a_rate_the_machine_cannot_hold_is_flagged(tmp_path: Path) -> None:
    """20 kHz: a 50 us period, shorter than one plant tick of Python on any machine, so the plant misses
    most of its ticks; the run completes and says, in one warning line, that the rate was not held.  Under
    SCHED_FIFO the plant, its ticks back to back, leaves its CPU part of the time (overload_yields)."""
    out = tmp_path / "fast"
    result = subprocess.run(
        [*_run_graph(), "--params", str(CONFIG), "--mode", "realtime", "--duration", "0.5", "--out", str(out),
         "--domain-id", "86", "--no-record", "--quiet", "-p", "sim.rate_hz:=20000.0"],
        capture_output=True,
        text=True,
        timeout=180,
    )  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    lines = [line for line in result.stderr.splitlines() if "missed their deadline" in line]
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("run_graph: warning: plant_simulator: ")
    assert "the machine did not hold 20000 Hz (the graph used " in lines[0] and "--stall-probe" in lines[0]
    summary = json.loads((out / "summary.json").read_text())
    plant = summary["nodes"]["plant_simulator"]
    assert plant["deadline_misses"] > 0.01 * plant["ticks"]
    assert lines[0].removeprefix("run_graph: warning: ") in summary["run"]["warnings"]
    if plant["scheduling"].startswith("SCHED_FIFO"):
        assert plant["overload_yields"] > 0
