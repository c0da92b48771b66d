"""``run_graph --two-hosts``: the rig's nodes and the controller in two network namespaces, DDS over
UDP across a veth pair, with the link's faults (what issue 15 asks of the graph over a link).

* lockstep under 5 % loss and across a 2 s partition: complete, every /halfcar/state field equal
  to the offline ``simulate`` within 1e-9 (reliable QoS repairs what the link lost);
* lockstep across a partition longer than ``sim.lockstep_timeout``: the one-line lockstep-timeout
  error naming the missing command; the bag valid and complete up to the failure;
* realtime under 2 % loss: the loop holds (the median command answers the state one period before;
  a lost datagram costs its period, not a repair), the link verdict consistent with its share;
* realtime across a partition from 3 s to 5 s: passive within ``sim.command_timeout`` plus one step,
  the loop closed again within 1 s of the end (measured in the bag), no message of the rig's own
  nodes lost, and ``analyze`` shows the window;
* realtime over a link slower than the streams need: one line saying the link did not carry them;
* SIGINT and SIGKILL of run_graph, and a stale link of a dead run: no namespace left.

They skip with one line where namespaces cannot be made (a failure with HALFCAR_REQUIRE_NETNS=1).
The realtime runs set ``sim.command_timeout`` to 50 ms: on a loaded 2-core machine the host now and
then stalls the rig for tens of ms, which is not the link's doing (the default 5 ms is for a quiet
rig; the bench measures the command age with it).  They step at 250 Hz: what they test (the
fallback, the recovery, the link's verdict, the cleanup) does not depend on the rate, and at 1 kHz
the two-host graph over UDP needs more than two cores of a VM that runs at a quarter of its usual
speed (2.1-2.3 cores measured, 19-21 % deadline misses), which the link would then be blamed for.
The bench measures the two-host realtime graph at 1 kHz.  Domains 120-128.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from halfcar_ros.graph.link_capacity import FALLBACK_SHARE_LIMIT
from halfcar_ros.graph.netns import list_namespaces
from halfcar_ros.graph.processes import package_lib_dir
from halfcar_ros.graph.summary import TEARDOWN_HUNG
from halfcar_ros.topics import COMMAND, POWER, ROAD, STATE

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config" / "halfcar.yaml"
RIG = ["plant_simulator", "power_monitor", "recorder", "road_profile"]
TIMEOUT_S = 0.05  # sim.command_timeout of the realtime runs (see the module docstring)
RT_RATE_HZ = 250  # sim.rate_hz of the realtime runs (see the module docstring)
REALTIME = ("--mode", "realtime", "-p", f"sim.rate_hz:={RT_RATE_HZ}.0", "-p", f"sim.command_timeout:={TIMEOUT_S}")

pytestmark = pytest.mark.usefixtures("netns")


def _run_graph(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(package_lib_dir() / "run_graph"), "--params", str(CONFIG), "--two-hosts", "--record", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def _summary(out: Path) -> dict[str, Any]:
    loaded: dict[str, Any] = json.loads((out / "logs" / "summary.json").read_text())
    return loaded


def _fields(bag: Any, layout: Any) -> dict[str, np.ndarray]:
    rows = bag.rows[layout.name]
    return {name: rows[:, i] for i, name in enumerate(layout.fields)}


def _link_fault_lines(stdout: str) -> list[str]:
    return [line for line in stdout.splitlines() if line.startswith("[run_graph] link fault: ")]


def _assert_link_removed(summary: dict[str, Any]) -> None:
    names = set(summary["two_hosts"]["namespaces"].values())
    assert set(summary["two_hosts"]["namespaces_removed"]) == names
    assert not names & set(list_namespaces())


def _oracle(duration: float) -> np.ndarray:
    from halfcar_ros.core.params import load_params
    from halfcar_ros.core.simulation import simulate

    params = load_params(CONFIG, overrides={"sim.duration": duration, "controller.algorithm": "composite"})
    states: np.ndarray = simulate(params).topics[STATE.name]
    return states


def _assert_equals_oracle(out: Path, duration: float) -> None:
    from halfcar_ros.bag.reader import load_bag

    got = load_bag(out).rows[STATE.name]
    reference = _oracle(duration)
    assert got.shape == reference.shape
    np.testing.assert_array_equal(got[:, 1], np.arange(reference.shape[0]))
    np.testing.assert_allclose(got, reference, rtol=0.0, atol=1e-9)


def test_lockstep_over_a_link_losing_5_percent_equals_the_offline_run(tmp_path: Path) -> None:
    out = tmp_path / "loss"
    result = _run_graph("--mode", "lockstep", "--controller", "composite", "--duration", "2", "--out", str(out),
                        "--domain-id", "120", "--link-loss", "5", "--quiet")  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    summary = _summary(out)
    hosts = summary["two_hosts"]
    assert hosts["placement"] == {"rig": RIG, "ecu": ["controller"]}
    assert hosts["discovery"]["choice"] == "subnet" and hosts["discovery"]["why"]
    [loss] = hosts["link_faults"]
    assert loss["fault"] == "loss" and loss["pct"] == 5.0 and loss["started_s"] < 0 < loss["ended_s"]
    # both ways, counted; and the streams crossed the link (every state to the ECU, every command back)
    assert loss["dropped_packets_arriving_at"]["rig"] > 0 and loss["dropped_packets_arriving_at"]["ecu"] > 0
    assert loss["udp_packets_in"]["ecu"] > 2000 and loss["udp_packets_in"]["rig"] > 2000
    lines = _link_fault_lines(result.stdout)
    assert len(lines) == 2 and "loss 5 %" in lines[0] and f"{loss['dropped_packets']} packets dropped" in lines[1]
    _assert_link_removed(summary)
    _assert_equals_oracle(out, 2.0)
    print(f"\nlockstep, 5 % loss: {loss['dropped_packets']} packets dropped, equal to simulate; step time "
          f"{summary['nodes']['plant_simulator']['step_time_us']:.0f} us")  # fmt: skip


def test_a_composed_rig_over_a_lossy_link_equals_the_offline_run(tmp_path: Path) -> None:
    """``--composed``: the rig's three nodes as one process (rig_container) in ``rig``, the controller in ``ecu``."""
    out = tmp_path / "composed"
    result = _run_graph("--mode", "lockstep", "--controller", "composite", "--duration", "2", "--out", str(out),
                        "--domain-id", "129", "--link-loss", "2", "--composed", "--quiet")  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    summary = _summary(out)
    assert summary["two_hosts"]["placement"] == {"rig": RIG, "ecu": ["controller"]}
    assert set(summary["run"]["cpu"]["by_process"]) == {"rig_container", "controller", "recorder"}
    [loss] = summary["two_hosts"]["link_faults"]
    assert loss["udp_packets_in"]["ecu"] > 2000 and loss["udp_packets_in"]["rig"] > 2000  # across the link
    _assert_link_removed(summary)
    _assert_equals_oracle(out, 2.0)


def test_lockstep_across_a_2s_partition_completes_equal_to_the_offline_run(tmp_path: Path) -> None:
    out = tmp_path / "partition"
    result = _run_graph("--mode", "lockstep", "--controller", "composite", "--duration", "4", "--out", str(out),
                        "--domain-id", "121", "--link-partition", "0.5:2.5", "--quiet")  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    summary = _summary(out)
    [partition] = summary["two_hosts"]["link_faults"]
    assert partition["fault"] == "partition" and partition["dropped_packets"] > 0
    assert 0.5 <= partition["started_s"] < partition["ended_s"] and partition["ended_s"] >= 2.5
    lines = _link_fault_lines(result.stdout)
    assert len(lines) == 2 and "partition on" in lines[0] and "partition off" in lines[1], lines
    assert summary["run"]["warnings"] == []
    _assert_link_removed(summary)
    _assert_equals_oracle(out, 4.0)


def test_lockstep_partition_longer_than_the_timeout_fails_naming_the_command_and_the_bag_is_valid(
    tmp_path: Path,
) -> None:
    from halfcar_ros.bag.reader import load_bag
    from halfcar_ros.bag.stream import verify_bag

    out = tmp_path / "long"
    result = _run_graph("--mode", "lockstep", "--duration", "20", "--out", str(out), "--domain-id", "122",
                        "-p", "sim.lockstep_timeout:=1.0", "--link-partition", "0.5:120", "--quiet")  # fmt: skip
    assert result.returncode == 1, result.stdout + result.stderr
    # (a node whose Fast DDS teardown hung, rarely, after its summary is one warning line more: not this test's)
    *warnings, error = [line for line in result.stderr.strip().splitlines() if TEARDOWN_HUNG not in line]
    assert "plant_simulator exited with code 1" in error and "lockstep timeout" in error, error
    assert "command for step" in error and COMMAND.name in error, error
    assert "is the controller running?" in error and "sim.lockstep_timeout = 1 s" in error, error
    # what crossed no link was never acknowledged: the command the plant waited for at least (the
    # plant's last states too where the partition fell before their acknowledgements: beside two hogs
    # it once fell after), and whatever else a node sent across before its end
    unacknowledged = ": not every reader had acknowledged the last messages "
    lost = (f"run_graph: warning: controller: {COMMAND.name}{unacknowledged}",
            f"run_graph: warning: plant_simulator: {STATE.name}{unacknowledged}")  # fmt: skip
    assert any(line.startswith(lost) for line in warnings), result.stderr
    assert all(line.startswith("run_graph: warning: ") and unacknowledged in line for line in warnings), warnings
    summary = _summary(out)
    [partition] = summary["two_hosts"]["link_faults"]
    assert partition["dropped_packets"] > 0  # ended with the run, before its T1
    assert any("at the run's end" in line for line in _link_fault_lines(result.stdout))
    _assert_link_removed(summary)
    # the bag: closed, every chunk's CRC right, and every message up to the failure there
    assert "PROVISIONAL" not in (out / "metadata.yaml").read_text()
    assert verify_bag(out) > 0
    bag = load_bag(out)
    plant = summary["nodes"]["plant_simulator"]
    n = bag.rows[STATE.name].shape[0]
    assert n == plant["published"][STATE.name] and 0 < n < 20001
    for layout in (STATE, POWER, ROAD, COMMAND):
        k = bag.rows[layout.name][:, 1]
        np.testing.assert_array_equal(k, np.arange(k.size), err_msg=layout.name)  # gap-free from step 0
    # the plant waited for command n - 1, which the partition kept from it.  The ECU sends each command
    # to the plant and to the recorder in datagrams of their own, and the partition may fall between
    # them: the recorder has the commands up to n - 2 or n - 1 (one the plant lacked), or one fewer
    assert n - 2 <= bag.rows[COMMAND.name].shape[0] <= n
    assert bag.rows[POWER.name].shape[0] == n


def _sim_time_at(bag: Any, wall_time: float) -> float:
    """Simulated time of the state the plant published at that wall-clock time (its publish time in
    the bag: a recorder held off by a busy machine receives states late, the plant stamps them as sent)."""
    stamps = bag.publish_times[STATE.name]
    return float(bag.rows[STATE.name][int(np.argmin(np.abs(stamps - wall_time * 1e9))), 0])


def _windows(t: np.ndarray, flag: np.ndarray, h: float) -> list[tuple[int, int]]:
    """Index ranges [first, last] of the runs of passive states."""
    on = np.concatenate(([False], flag != 0, [False]))
    edges = np.flatnonzero(np.diff(on.astype(int)))
    return [(int(a), int(b) - 1) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def test_realtime_over_a_link_losing_2_percent_holds_the_loop(tmp_path: Path) -> None:
    from halfcar_ros.bag.reader import load_bag

    out = tmp_path / "rt_loss"
    duration = 10.0
    result = _run_graph(*REALTIME, "--controller", "composite", "--duration", str(duration),
                        "--out", str(out), "--domain-id", "123", "--link-loss", "2", "--quiet")  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    summary = _summary(out)
    plant = summary["nodes"]["plant_simulator"]
    [loss] = summary["two_hosts"]["link_faults"]
    assert loss["dropped_packets"] > 0
    st = _fields(load_bag(out), STATE)
    np.testing.assert_array_equal(st["k"], np.arange(round(duration * RT_RATE_HZ) + 1))
    share = float(np.mean(st["passive_fallback"] != 0))
    assert plant["fallback_steps"] == int(np.sum(st["passive_fallback"] != 0))
    # Best effort, newest only: a lost datagram costs the period it was sent in, so the typical
    # command answers the state one period before (a reliable reader would hold every later state
    # back until a repair, 50 ms).  Going passive takes 50 ms without a command: at 2 % loss that is
    # the machine (a vCPU taken away, softirqs starved by other load), not the link; the verdict's
    # line is printed then and says which share it saw.
    p50, p99 = plant["command_age_p50_ms"], plant["command_age_p99_ms"]
    assert p50 < TIMEOUT_S * 1e3, p50  # the loop held: most steps applied a command younger than the timeout
    verdict = summary["two_hosts"]["link_verdict"]
    assert verdict["carried"] is (verdict["link_fallback_share"] <= FALLBACK_SHARE_LIMIT)
    assert (verdict["text"] is None) is verdict["carried"]
    assert (verdict["text"] is not None) is ("did not carry" in result.stderr)
    assert np.isfinite(p99) and verdict["command_age_p99_ms"] == p99
    print(f"\nrealtime, 2 % loss ({loss['dropped_packets']} packets dropped): passive {100 * share:.2f} % of "
          f"steps, command age p50 {p50:.1f} ms, p99 {p99:.1f} ms")  # fmt: skip


def test_realtime_partition_falls_back_and_recovers_and_analyze_shows_the_window(tmp_path: Path) -> None:
    from halfcar_ros.bag.reader import load_bag

    out = tmp_path / "rt_partition"
    duration, h = 7.0, 1.0 / RT_RATE_HZ
    result = _run_graph(*REALTIME, "--controller", "composite", "--duration", str(duration),
                        "--out", str(out), "--domain-id", "124", "--link-partition", "3:5", "--quiet")  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    summary = _summary(out)
    [partition] = summary["two_hosts"]["link_faults"]
    assert partition["dropped_packets"] > 0
    bag = load_bag(out)
    n = round(duration / h) + 1
    for layout in (STATE, POWER, ROAD):  # the rig's own nodes: nothing lost
        np.testing.assert_array_equal(bag.rows[layout.name][:, 1], np.arange(n), err_msg=layout.name)
    st = _fields(bag, STATE)
    t0, t1 = _sim_time_at(bag, partition["wall_time_started"]), _sim_time_at(bag, partition["wall_time_ended"])
    windows = [(a, b) for a, b in _windows(st["t"], st["passive_fallback"], h) if st["t"][b] > t0 - 0.5]
    first, last = next((a, b) for a, b in windows if st["t"][a] < t1)  # the window the partition made
    fb_start, fb_end = st["t"][first] - h, st["t"][last]  # state k carries the flag of the step ending at t_k
    # passive within command_timeout plus one step: the age of the command the first passive step
    # held is just over the timeout (the last command through came from before the partition)
    age = st["command_age"][first]
    assert TIMEOUT_S < age <= TIMEOUT_S + h + 1e-9, age
    last_command_t = fb_start - age
    assert abs(last_command_t - t0) < 0.25, (last_command_t, t0)  # that command was the partition's last
    assert fb_start <= t0 + 0.25 + TIMEOUT_S + h
    # passive throughout, closed again after the partition's end (how soon is the machine's and the link's)
    assert (st["u_f"][first : last + 1] == 0).all() and (st["u_r"][first : last + 1] == 0).all()
    assert fb_end > t1 - 0.25, (fb_end, t1)
    closed = (st["t"] > fb_end) & (st["passive_fallback"] == 0)
    assert closed.any() and np.abs(st["u_f"][closed]).max() > 0
    # analyze shows the window: a note of the run and a figure
    report = tmp_path / "report"
    analyze = subprocess.run(
        [sys.executable, "-m", "halfcar_ros.cli.analyze", str(out), "--out", str(report), "--quiet"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert analyze.returncode == 0, analyze.stdout + analyze.stderr
    doc = json.loads((report / "metrics.json").read_text())
    [run] = doc["runs"].values()
    notes = [note for note in run["notes"] if note.startswith("passive fallback windows in the bag")]
    assert len(notes) == 1 and f"{fb_start:.3f}-{fb_end:.3f} s ({last - first + 1} steps)" in notes[0], run["notes"]
    assert any(name.startswith("fallback_") for name in doc["figures"]), doc["figures"]
    print(f"\nrealtime partition {t0:.3f}-{t1:.3f} s (sim): passive {fb_start:.3f}-{fb_end:.3f} s, "
          f"{(fb_start - last_command_t) * 1e3:.0f} ms after the last command, loop closed "
          f"{(fb_end - t1) * 1e3:.0f} ms after the end")  # fmt: skip


def test_realtime_over_a_link_slower_than_the_streams_says_so(tmp_path: Path) -> None:
    from halfcar_ros.graph.link_capacity import FALLBACK_SHARE_LIMIT

    out = tmp_path / "slow"
    # the states alone need about 0.6 Mbit/s to the ECU (250 a second of ~300 bytes on the wire)
    result = _run_graph(*REALTIME, "--duration", "3", "--out", str(out), "--domain-id", "125",
                        "--link-rate", "250kbit", "--quiet")  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    warnings = [line for line in result.stderr.splitlines() if "did not carry" in line]
    assert len(warnings) == 1, result.stderr
    line = warnings[0]
    assert line.startswith("run_graph: warning: the link did not carry the state and command streams: ")
    for fragment in ("ran passive outside the plant's own deadline misses", "command age p50", "p99",
                     "--link-rate 250kbit: tbf dropped"):  # fmt: skip
        assert fragment in line, line
    summary = _summary(out)
    verdict = summary["two_hosts"]["link_verdict"]
    assert verdict["carried"] is False and verdict["link_fallback_share"] > FALLBACK_SHARE_LIMIT
    assert verdict["text"] in summary["run"]["warnings"] and line.endswith(verdict["text"])
    [rate] = summary["two_hosts"]["link_faults"]
    assert rate["fault"] == "rate" and rate["bps"] == 250_000 and rate["dropped_packets"] > 0
    recording = summary["run"]["recording"]  # what the bag lacks is the ECU's, carried over the link
    assert recording["missing"] == recording["missing_over_link"], recording
    lacks = [w for w in summary["run"]["warnings"] if w.startswith("over the link, the bag lacks")]
    assert len(lacks) == (1 if recording["missing"] else 0) and recording["complete"] == (not lacks), lacks
    # a controller that no state reached (the link too slow even for endpoint discovery) cannot see the
    # run's end; run_graph stops it then, and says so
    stopped = [w for w in summary["run"]["warnings"] if "the run's end did not reach it over the link" in w]
    assert len(stopped) == int(summary["nodes"]["controller"].get("stopped_by_signal", False)), stopped
    _assert_link_removed(summary)


def _start_long_run(tmp_path: Path, domain: str) -> tuple[subprocess.Popen[str], Path, Path]:
    out = tmp_path / "run"
    stdout = tmp_path / "stdout.txt"
    proc = subprocess.Popen(
        [str(package_lib_dir() / "run_graph"), "--params", str(CONFIG), "--two-hosts", "--record",
         *REALTIME, "--duration", "60", "--out", str(out), "--domain-id", domain],
        stdout=stdout.open("w"), stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        logs = list(tmp_path.glob("run_graph_*/plant_simulator.events.jsonl"))
        if any('"started"' in log.read_text("utf-8", "replace") for log in logs):
            time.sleep(1.0)  # a second of states in the bag
            return proc, out, stdout
        time.sleep(0.2)
    proc.kill()
    pytest.fail(f"the plant did not start within 90 s: {stdout.read_text()[-2000:]}")


def _ours(pid: int) -> list[str]:
    return [name for name in list_namespaces() if name.startswith(f"halfcar-{pid}-")]


def test_sigint_of_a_two_host_run_removes_the_link(tmp_path: Path) -> None:
    proc, out, _ = _start_long_run(tmp_path, "126")
    assert len(_ours(proc.pid)) == 2
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=90) == 130
    summary = _summary(out)
    assert summary["run"]["error"] == "interrupted"
    _assert_link_removed(summary)
    assert _ours(proc.pid) == []


def test_sigkill_of_a_two_host_run_leaves_no_namespace_or_node(tmp_path: Path) -> None:
    from halfcar_ros.bag.reader import load_bag

    proc, out, _ = _start_long_run(tmp_path, "127")
    names = _ours(proc.pid)
    assert len(names) == 2
    inside = [int(p) for name in names for p in subprocess.run(["ip", "netns", "pids", name], capture_output=True,
                                                              text=True, check=True).stdout.split()]  # fmt: skip
    assert len(inside) >= 5  # four nodes in the rig, the controller in the ECU
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    deadline = time.monotonic() + 30
    while (_ours(proc.pid) or any(Path(f"/proc/{pid}").exists() for pid in inside)) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert _ours(proc.pid) == []  # the guardian removed the link
    assert not [pid for pid in inside if Path(f"/proc/{pid}").exists()]
    k = load_bag(out).rows[STATE.name][:, 1]  # the recorder, sent SIGTERM, closed its bag: valid, gap-free
    assert k.size > 0
    np.testing.assert_array_equal(k, np.arange(k.size))


def test_a_dead_runs_link_is_removed_before_the_next_run_with_static_peers(tmp_path: Path) -> None:
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = f"halfcar-{dead.pid}-1-0123abcd-rig"  # its owner has gone
    subprocess.run(["ip", "netns", "add", stale], check=True)
    try:
        out = tmp_path / "next"
        result = _run_graph("--mode", "lockstep", "--duration", "0.05", "--out", str(out), "--domain-id", "128",
                            "--discovery", "static", "--quiet")  # fmt: skip
        assert result.returncode == 0, result.stdout + result.stderr
        hosts = _summary(out)["two_hosts"]
        assert stale in hosts["stale_links_removed"]
        assert hosts["discovery"]["choice"] == "static"
        addresses = hosts["addresses"]
        assert hosts["discovery"]["static_peers"] == {"rig": addresses["ecu"], "ecu": addresses["rig"]}
        _assert_equals_oracle(out, 0.05)
        assert stale not in list_namespaces()
    finally:
        subprocess.run(["ip", "netns", "delete", stale], capture_output=True)


def test_two_hosts_without_root_is_one_line_before_anything_starts(tmp_path: Path) -> None:
    if os.geteuid() != 0:
        pytest.skip("not root: the netns fixture's reason is this test's subject")
    out = tmp_path / "out"
    tmp_path.chmod(0o777)
    result = subprocess.run(
        ["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups", str(package_lib_dir() / "run_graph"),
         "--params", str(CONFIG), "--two-hosts", "--no-record", "--out", str(out)],
        capture_output=True, text=True, timeout=60, env={**os.environ, "HOME": str(tmp_path)},
    )  # fmt: skip
    assert result.returncode == 2, result.stdout + result.stderr
    assert result.stderr.strip() == (
        "run_graph: error: --two-hosts: two-host link: creating network namespaces needs root (run as root, e.g. "
        "with sudo)"
    )
    assert result.stdout == "" and list(tmp_path.iterdir()) == []  # no out folder, no log folder
