"""Run-time faults through ``run_graph`` (every node its own process, recorded): what a HIL rig meets.

* realtime, the controller SIGKILLed mid-run and started again (``--kill controller@T
  --restart controller@T2``): the plant falls back to passive within ``sim.command_timeout``
  (measured in the bag: from the last command's time to the first passive state), keeps stepping,
  the recorder keeps recording (no state missing), the plant summary lists the fallback window,
  the analysis metrics (``hil_*``) show it, and after the restart the loop closes again -- with the
  estimates restarted from ``controller.M_hat_0``/``I_hat_0`` (the controller keeps no state
  across processes);
* lockstep, the controller killed: the plant ends the run after ``sim.lockstep_timeout`` with a
  clear error, run_graph exits 1 naming it, and the bag is closed and valid (our reader and
  rosbags' AnyReader read it, with the same counts);
* the recorder SIGKILLed mid-run: the run goes on; ``bag_repair`` recovers every message older
  than the recorder's last flush (nothing missing up to there, at most ``flush_interval`` lost);
* realtime, the power monitor stopped (SIGSTOP: starved) until the plant has ended: the plant names
  the topic whose last states were not acknowledged, and the power monitor, running again, ends the
  run at once naming the states that can no longer come;
* an output folder that cannot be created (under a regular file; under /proc, where even root
  cannot create folders): one line and exit 2 before any node runs.

Domains 114-117; LOCALHOST discovery (run_graph sets it).
"""

from __future__ import annotations

import fcntl
import json
import os
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from halfcar_ros.graph.processes import package_lib_dir
from halfcar_ros.nodes.middleware import SHM_DIR
from halfcar_ros.topics import COMMAND, CONTROLLER_STATE, POWER, STATE

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config" / "halfcar.yaml"


def _run_graph(*args: str, timeout: float = 240) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(package_lib_dir() / "run_graph"), "--params", str(CONFIG), "--quiet", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


#: a Fast DDS segment's lock file: fastrtps_<16 hex digits>_el (not the ports' fastrtps_port<N>_el)
SEGMENT_LOCKS = "fastrtps_" + "?" * 16 + "_el"


def _locked(lock_file: Path) -> bool:
    """Whether a live process holds this Fast DDS lock file (flock), i.e. its segment is in use."""
    try:
        with lock_file.open("ab") as f:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except FileNotFoundError:
        return True  # removed meanwhile: not left behind
    except OSError:
        return True
    return False


def _summary(out: Path) -> dict[str, Any]:
    path = out / "logs" / "summary.json"
    loaded: dict[str, Any] = json.loads((path if path.is_file() else out / "summary.json").read_text())
    return loaded


def _fields(bag: Any, layout: Any) -> dict[str, np.ndarray]:
    rows = bag.rows[layout.name]
    return {name: rows[:, i] for i, name in enumerate(layout.fields)}


def test_realtime_controller_killed_then_restarted(tmp_path: Path) -> None:
    from halfcar_ros.analysis.runs import load_run
    from halfcar_ros.bag.reader import load_bag
    from halfcar_ros.core.metrics import run_metrics
    from halfcar_ros.core.params import load_params

    out = tmp_path / "rt"
    duration, kill_at, restart_at = 20.0, 2.0, 3.0  # the restart takes 1-4 s on a loaded machine, 16 s seen
    # 0.2 s: on a loaded 2-core machine commands are now and then tens of ms late; the outage must
    # stand out as the one long window (the default 5 ms is for a quiet rig)
    timeout_s = 0.2
    result = _run_graph(
        "--mode", "realtime", "--controller", "composite", "--duration", str(duration), "--out", str(out),
        "--record", "--domain-id", "114", "--kill", f"controller@{kill_at}", "--restart", f"controller@{restart_at}",
        "-p", f"sim.command_timeout:={timeout_s}",
    )  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    params = load_params(CONFIG, overrides={"sim.mode": "realtime", "sim.command_timeout": timeout_s})
    h = params.sim.dt
    summary = _summary(out)
    faults = summary["run"]["faults"]
    assert [(f["action"], f["node"]) for f in faults] == [("kill", "controller"), ("restart", "controller")]
    assert summary["nodes"]["controller.killed1"]["exit_code"] == -9
    assert summary["nodes"]["controller"]["exit_code"] == 0  # the restarted one ran to the end
    plant = summary["nodes"]["plant_simulator"]
    assert plant["exit_code"] == 0 and plant["steps_done"] == round(duration / h)  # kept stepping

    bag = load_bag(out)
    st = _fields(bag, STATE)
    stamps = bag.publish_times[STATE.name]  # the plant's clock: a busy recorder receives late
    k = st["k"]
    np.testing.assert_array_equal(k, np.arange(k.size))  # the recorder missed no state, fault or not
    assert k.size == round(duration / h) + 1

    def sim_time_at(wall_time: float) -> float:
        """Simulated time of the state the plant published at that wall-clock time."""
        return float(st["t"][int(np.argmin(np.abs(stamps - wall_time * 1e9)))])

    t_kill, t_restart = sim_time_at(faults[0]["wall_time"]), sim_time_at(faults[1]["wall_time"])
    windows = plant["fallback_windows"]
    fb_start, fb_end = max(windows, key=lambda w: w[1] - w[0])  # the outage: the longest fallback window
    assert t_kill - 0.3 < fb_start < t_kill + timeout_s + 0.3, (t_kill, windows)
    assert fb_end > t_restart, (t_restart, windows)  # passive until the new controller answered
    fallback = st["passive_fallback"] != 0
    assert plant["fallback_steps"] == int(fallback.sum())
    # state k carries the fallback flag of the step that ended at t_k: the window's first state is at fb_start + h
    first_fb = int(np.argmin(np.abs(st["t"] - fb_start - h)))
    assert fallback[first_fb] and not fallback[first_fb - 1], st["t"][first_fb]
    in_window = (st["t"] > fb_start + h / 2) & (st["t"] < fb_end + h / 2)
    assert fallback[in_window].all()
    assert (st["u_f"][fallback] == 0).all() and (st["u_r"][fallback] == 0).all()
    # the status topic (recorded) announced the window: fallback_start at its start, fallback_end at its end
    events = [json.loads(text) for text in bag.topics["/halfcar/status"]["data"]]
    plant_events = [e for e in events if e.get("node") == "plant_simulator"]
    assert any(e["event"] == "fallback_start" and abs(e["t"] - fb_start) < 1e-9 for e in plant_events), plant_events
    assert any(e["event"] == "fallback_end" and abs(e["t"] - fb_end) < 1e-9 for e in plant_events), plant_events
    # fallback latency (simulated time): passive from the first step whose command, the killed controller's
    # last one the plant received, is older than the timeout (state k carries the age applied over step k-1)
    age_fb = float(st["command_age"][first_fb])
    assert timeout_s < age_fb <= timeout_s + h + 1e-9, age_fb
    assert st["command_age"][first_fb - 1] <= timeout_s
    plant_last_cmd = fb_start - age_fb
    # the bag's commands published before the restart (the new controller's first answers may be to older
    # states): none newer than the plant's last.  The bag can lack the killed controller's last ones: a
    # recorder behind on a loaded machine had not received them when their writer was killed
    cmd = _fields(bag, COMMAND)
    cmd_stamps = bag.publish_times[COMMAND.name]
    last_cmd = cmd["t"][cmd_stamps < faults[1]["wall_time"] * 1e9].max()
    assert last_cmd <= plant_last_cmd + 1e-9, (last_cmd, plant_last_cmd)
    # run_graph read the bag's commands against the plant's: those it lacks are the fault's, said, not a failure
    lacking = summary["run"]["recording"]["topics"].get("/halfcar/command", {}).get("applied_not_recorded")
    if last_cmd >= plant_last_cmd - 1e-9:
        assert lacking is None and summary["run"]["recording"]["complete"], summary["run"]["recording"]
    else:
        assert lacking["t_to"] == pytest.approx(plant_last_cmd, abs=1e-9) and lacking["t_from"] > last_cmd, lacking
        assert 1 <= lacking["count"] <= round((plant_last_cmd - last_cmd) / h), lacking
        assert summary["run"]["recording"]["complete"] is False and summary["run"]["ok"] is True
        assert any(w.startswith(f"the bag lacks {lacking['count']} commands") for w in summary["run"]["warnings"])
    # the closed loop resumed after the restart: fresh commands applied again
    after = st["t"] > fb_end
    assert (~fallback[after]).any() and np.abs(st["u_f"][after & ~fallback]).max() > 0
    # the restarted controller's estimates start again from M_hat_0 / I_hat_0
    cs = _fields(bag, CONTROLLER_STATE)
    first_new = int(np.argmax(bag.publish_times[CONTROLLER_STATE.name] > faults[1]["wall_time"] * 1e9))
    assert abs(cs["M_hat"][first_new] - params.controller.M_hat_0) < 1.0, cs["M_hat"][first_new]
    assert abs(cs["I_hat"][first_new] - params.controller.I_hat_0) < 1.0, cs["I_hat"][first_new]
    last_old = first_new - 1
    # the analysis sees the fault: share of passive steps and the largest command age
    run = load_run(out)
    metrics = run_metrics(run.topics, run.params)
    share = metrics["hil_passive_fallback_share"]["value"]
    assert share == pytest.approx(fallback.mean()) and share >= (fb_end - fb_start) / duration - 0.01
    # (the largest age: at least the outage; commands answering replayed states may shorten it)
    assert metrics["hil_command_age_max"]["value"] >= t_restart - t_kill
    print(
        f"\nrealtime controller kill at t = {t_kill:.3f} s (sim): fallback at {fb_start:.3f} s, latency "
        f"{age_fb * 1e3:.1f} ms after the last command (command_timeout {timeout_s * 1e3:g} ms); restart at "
        f"{t_restart:.3f} s, loop closed again at {fb_end:.3f} s (+{fb_end - t_restart:.2f} s: process start-up and "
        f"discovery); passive share {share:.3f}; {k.size} states recorded, none missing; M_hat "
        f"{cs['M_hat'][last_old]:.2f} kg before the kill, {cs['M_hat'][first_new]:.2f} kg after the restart; "
        f"{len(windows)} fallback windows in all"
    )


def test_lockstep_controller_killed_plant_stops_after_timeout_and_bag_is_valid(tmp_path: Path) -> None:
    from rosbags.highlevel import AnyReader

    from halfcar_ros.bag.reader import load_bag

    out = tmp_path / "ls"
    segments_before = set(SHM_DIR.glob(SEGMENT_LOCKS))
    result = _run_graph(
        "--mode", "lockstep", "--duration", "120", "--out", str(out), "--record", "--domain-id", "115",
        "-p", "sim.lockstep_timeout:=1.0", "--kill", "controller@1.0",
    )  # fmt: skip
    # the SIGKILLed controller's shared-memory segment is not left behind (nor any other of the run's)
    left = [path.name for path in set(SHM_DIR.glob(SEGMENT_LOCKS)) - segments_before if not _locked(path)]
    assert left == [], left
    assert result.returncode == 1, result.stdout + result.stderr
    *warnings, error = result.stderr.strip().splitlines()
    assert "plant_simulator exited with code 1" in error and "lockstep timeout" in error, error
    assert "is the controller running?" in error and "sim.lockstep_timeout = 1 s" in error, error
    # and at most the warning that a reader (the killed controller's, until it is known to be gone)
    # never acknowledged the plant's last states, and the one naming the commands the bag lacks (below)
    unacknowledged = f"run_graph: warning: plant_simulator: {STATE.name}: not every reader had acknowledged"
    lacks = "run_graph: warning: the bag lacks "
    assert all(line.startswith((unacknowledged, lacks)) for line in warnings), result.stderr
    assert sum(line.startswith(unacknowledged) for line in warnings) <= 1, result.stderr
    summary = _summary(out)
    assert summary["run"]["ok"] is False and summary["run"]["faults"][0]["node"] == "controller"
    plant = summary["nodes"]["plant_simulator"]
    assert plant["exit_code"] == 1 and "lockstep timeout" in plant["error"]
    # the bag is complete (closed by the recorder on SIGINT) and valid for two independent readers
    meta = (out / "metadata.yaml").read_text()
    assert "PROVISIONAL" not in meta
    bag = load_bag(out)
    states = bag.rows[STATE.name]
    n = states.shape[0]
    assert 100 < n < 120_000
    np.testing.assert_array_equal(states[:, 1], np.arange(n))
    commands = bag.rows[COMMAND.name][:, 1]
    np.testing.assert_array_equal(commands, np.arange(commands.size))
    # the plant waited for the command of its last state n - 1.  What the killed controller had sent
    # but the recorder not yet received died with its process (the recorder may lag a little): the
    # recorded commands are a gap-free prefix, at most one more than the plant got
    assert 0 < commands.size <= n, (commands.size, n)
    # the plant applied commands 0..n-2 (state k carries step k-1's): those the bag lacks are named, once
    missing = max(n - 1 - commands.size, 0)
    entry = summary["run"]["recording"]["topics"].get(COMMAND.name, {})  # no count of the killed writer's
    said = [line for line in warnings if line.startswith(lacks)]
    if missing:
        assert entry["applied_not_recorded"]["count"] == missing, entry
        assert len(said) == 1 and said[0].startswith(f"{lacks}{missing} commands the plant applied"), said
    else:
        assert "applied_not_recorded" not in entry and said == [], (entry, said)
    counts: dict[str, int] = {}
    with AnyReader([out]) as reader:
        for connection, _t, raw in reader.messages():
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
            if connection.topic == STATE.name and counts[STATE.name] == n:
                last = reader.deserialize(raw, connection.msgtype)
    for topic in (STATE.name, COMMAND.name, POWER.name):
        assert counts[topic] == bag.rows[topic].shape[0], topic
    assert list(last.data) == states[-1].tolist()


def test_a_sigkilled_process_shared_memory_is_removed_by_the_next_run(tmp_path: Path) -> None:
    """A process SIGKILLed with no peer left (in a graph the peers remove it) leaves its Fast DDS
    segment in /dev/shm; the next run_graph run removes it (older than ZOMBIE_MIN_AGE_S) and says so."""
    import os
    import signal

    from halfcar_ros.nodes.middleware import ZOMBIE_MIN_AGE_S

    before = set(SHM_DIR.glob(SEGMENT_LOCKS))
    env = {**os.environ, "ROS_DOMAIN_ID": "117", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    lone = subprocess.Popen(
        [str(package_lib_dir() / "power_monitor"), "--ros-args", "--params-file", str(CONFIG)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 180
    mine: list[Path] = []
    while not mine and time.monotonic() < deadline:
        time.sleep(0.1)
        mine = [path for path in set(SHM_DIR.glob(SEGMENT_LOCKS)) - before if _locked(path)]
    time.sleep(ZOMBIE_MIN_AGE_S + 0.5)
    lone.send_signal(signal.SIGKILL)
    lone.wait(timeout=30)
    assert mine and all(path.exists() and not _locked(path) for path in mine), mine  # zombies now
    out = tmp_path / "next"
    result = _run_graph(
        "--mode", "lockstep", "--duration", "0.05", "--out", str(out), "--no-record", "--domain-id", "117"
    )  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    assert not any(path.exists() or Path(str(path)[: -len("_el")]).exists() for path in mine)
    removed = _summary(out)["run"]["shm_zombies_removed"]
    assert removed["segments"] >= len(mine) and removed["freed_bytes"] > 0


def test_recorder_killed_bag_repair_recovers_everything_before_the_last_flush(tmp_path: Path) -> None:
    from halfcar_ros.bag.reader import load_bag

    out = tmp_path / "rec"
    kill_at, duration = 3.0, 5.0
    result = _run_graph(
        "--mode", "realtime", "--duration", str(duration), "--out", str(out), "--record", "--domain-id", "116",
        "--kill", f"recorder@{kill_at}",
    )  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    summary = _summary(out)
    fault = summary["run"]["faults"][0]
    assert fault["node"] == "recorder" and summary["nodes"]["recorder.killed1"]["exit_code"] == -9
    assert summary["nodes"]["plant_simulator"]["exit_code"] == 0  # the run went on without its recorder
    assert any("recorder was killed" in w and f"bag_repair {out}" in w for w in summary["run"]["warnings"])
    assert "run bag_repair" in result.stderr
    repair = subprocess.run(
        [str(package_lib_dir() / "bag_repair"), str(out)], capture_output=True, text=True, timeout=60
    )
    assert repair.returncode == 0, repair.stdout + repair.stderr
    bag = load_bag(out)
    flush = 1.0  # the recorder's default flush_interval [s]
    kill_ns = fault["wall_time"] * 1e9
    for layout in (STATE, POWER):
        rows, stamps = bag.rows[layout.name], bag.timestamps[layout.name]
        k = rows[:, 1]
        np.testing.assert_array_equal(k, np.arange(k.size), err_msg=layout.name)  # nothing missing up to the end
        # every message older than the last flush: at most flush_interval before the kill, give or take
        # the recorder's turn on a loaded machine (its timer, the host's stalls): 2 intervals
        assert stamps.max() >= kill_ns - 2 * flush * 1e9, (layout.name, (kill_ns - stamps.max()) / 1e9)
        assert stamps.max() <= kill_ns + 0.1e9
    lost_s = (kill_ns - bag.timestamps[STATE.name].max()) / 1e9
    print(f"\nrecorder SIGKILL: bag_repair recovered {bag.rows[STATE.name].shape[0]} states; last {lost_s:.3f} s lost")


@pytest.mark.parametrize("where", ["under_a_file", "under_proc"])
@pytest.mark.parametrize("record", ["--record", "--no-record"])
def test_unwritable_output_is_one_line_before_any_node_runs(tmp_path: Path, where: str, record: str) -> None:
    (tmp_path / "a_file").write_text("x")
    out = tmp_path / "a_file" / "run" if where == "under_a_file" else Path("/proc/halfcar_ros_test_run")
    result = _run_graph("--duration", "1", "--out", str(out), record, "--domain-id", "117", timeout=60)
    assert result.returncode == 2, result.stdout + result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("run_graph: error: --out") and str(out) in lines[0], lines
    assert "Traceback" not in result.stderr and result.stdout == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]  # no run_graph_* log folder, no node logs


def _processes_with(marker: str) -> list[int]:
    """pids of live processes whose command line contains ``marker``."""
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode("utf-8", "replace")
            except OSError:
                continue
            if marker in cmdline and int(entry.name) != os.getpid():
                pids.append(int(entry.name))
    return pids


def _start_and_wait_for_steps(
    tmp_path: Path, domain: str, terminal: int | None = None
) -> tuple[subprocess.Popen[str], Path, str]:
    """A long recorded realtime run_graph, its params file a copy of its own (to find its processes);
    its output to ``terminal`` (a pty's slave end) or nowhere."""
    params = tmp_path / "mine.yaml"
    params.write_text(CONFIG.read_text())
    out = tmp_path / "run"
    sink = terminal if terminal is not None else subprocess.DEVNULL
    proc = subprocess.Popen(
        [str(package_lib_dir() / "run_graph"), "--params", str(params), "--mode", "realtime", "--duration", "60",
         "--out", str(out), "--record", "--domain-id", domain],
        stdout=sink, stderr=sink, text=True,
    )  # fmt: skip
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:  # until the plant says it has stepped 2 s (2000 states published)
        events = [
            *out.glob("**/plant_simulator.events.jsonl"),
            *tmp_path.glob("run_graph_*/plant_simulator.events.jsonl"),
        ]
        if any('"t": 2.0' in path.read_text("utf-8", "replace") for path in events):
            break
        time.sleep(0.2)
    else:
        proc.kill()
        pytest.fail("the plant did not step 2 s within 120 s")
    return proc, out, str(params)


def test_sighup_to_run_graph_ends_the_run_cleanly(tmp_path: Path) -> None:
    """A closed terminal: every node stopped, the bag closed and valid, summary.json written, exit 130.

    run_graph writes to a pseudo-terminal that is hung up (its master closed) before the SIGHUP, as
    when a terminal window closes: from then on every write to it fails (EIO)."""
    import pty
    import signal

    from halfcar_ros.bag.reader import load_bag

    master, slave = pty.openpty()
    proc, out, marker = _start_and_wait_for_steps(tmp_path, "108", terminal=slave)
    os.close(slave)
    os.close(master)
    proc.send_signal(signal.SIGHUP)
    assert proc.wait(timeout=60) == 130
    assert _summary(out)["run"]["error"] == "interrupted"
    assert load_bag(out).rows[STATE.name].shape[0] > 500
    assert _processes_with(marker) == []


def test_a_sigkilled_run_graph_leaves_no_node_or_recorder_running(tmp_path: Path) -> None:
    import signal

    from halfcar_ros.bag.reader import load_bag

    proc, out, marker = _start_and_wait_for_steps(tmp_path, "109")
    assert len(_processes_with(marker)) >= 5  # run_graph and its children
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    deadline = time.monotonic() + 120
    while _processes_with(marker) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert _processes_with(marker) == []
    assert load_bag(out).rows[STATE.name].shape[0] > 500  # the recorder, sent SIGTERM, closed its bag


def test_a_power_monitor_stopped_past_the_plants_end_fails_the_run_naming_the_lost_states(tmp_path: Path) -> None:
    """The power monitor SIGSTOPped 1 s into a 5 s realtime run and let go once the plant has exited: the
    plant waited its 5 s for the acknowledgements and warns naming /halfcar/state; the power monitor
    fails the run at once (not the supervisor's 15 s later) naming the states it never got."""
    import signal

    params = tmp_path / "mine.yaml"
    params.write_text(CONFIG.read_text())
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [str(package_lib_dir() / "run_graph"), "--params", str(params), "--mode", "realtime", "--duration", "5",
         "--out", str(out), "--no-record", "--domain-id", "119", "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        log = out / "plant_simulator.log"  # (unrecorded: the logs are in the folder itself)
        deadline = time.monotonic() + 180
        while not (log.is_file() and "starting" in log.read_text("utf-8", "replace")):
            assert time.monotonic() < deadline, "the plant did not start within 180 s"
            time.sleep(0.2)
        time.sleep(1.0)
        mine = set(_processes_with(str(params)))
        monitor = [pid for pid in mine if pid in _processes_with("/halfcar_ros/power_monitor ")]
        plant = [pid for pid in mine if pid in _processes_with("/halfcar_ros/plant_simulator ")]
        assert len(monitor) == 1 and len(plant) == 1, (monitor, plant)
        os.kill(monitor[0], signal.SIGSTOP)
        deadline = time.monotonic() + 120
        while Path(f"/proc/{plant[0]}").exists() and "zombie" not in _state(plant[0]):
            assert time.monotonic() < deadline, "the plant did not end within 120 s"
            time.sleep(0.2)
        os.kill(monitor[0], signal.SIGCONT)
        _stdout, stderr = proc.communicate(timeout=120)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == 1, stderr
    error = stderr.strip().splitlines()[-1]
    assert error.startswith(
        f"run_graph: error: power_monitor exited with code 1: [ERROR] {STATE.name}: the plant's writer has gone "
        "after state "
    ), stderr
    assert error.endswith("..5000 never arrived, and the energy integrals would stop short"), error
    warnings = _summary(out)["run"]["warnings"]
    assert any(w.startswith(f"plant_simulator: {STATE.name}: not every reader had acknowledged") for w in warnings)
    assert _summary(out)["nodes"]["plant_simulator"]["unacknowledged"] == [STATE.name]


def _state(pid: int) -> str:
    """The process's state from /proc (e.g. "Z (zombie)"), empty once it is gone."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return ""
    return next((line.split(":", 1)[1].strip() for line in status.splitlines() if line.startswith("State:")), "")
