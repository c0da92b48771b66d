"""run_graph: run the node graph, every node its own process, exactly as ``ros2 run`` starts it.

``run_graph --params config/halfcar.yaml --controller composite --mode lockstep --duration 5 --out DIR``

* Validates the params file (and the overrides) with the core loader first: a bad value is one
  line and exit code 2, before any process starts.  An existing ``DIR`` is an error (exit 2).
* Resolves each executable as ``ros2 run halfcar_ros <exe>`` does:
  ``ament_index_python.get_package_prefix('halfcar_ros')/lib/halfcar_ros/<exe>`` (build with
  colcon and ``source install/setup.bash``), and starts it with
  ``--ros-args --params-file FILE -p controller.algorithm:=... -p sim.mode:=... -p sim.duration:=...``.
* Validates the road too (a CSV road file is read and checked, exactly as road_profile will) and
  that ``DIR`` can be created: every bad input is refused before any process starts.
* Every process gets the run's own ``ROS_DOMAIN_ID`` (``--domain-id``, else ``$HALFCAR_DOMAIN_ID``,
  else one derived from the pid in 50..99; allowed 0..232, Fast DDS's limit for its ports) and
  ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``.
* Order: [recorder], power_monitor, controller, road_profile, plant_simulator.  The plant waits
  for its subscribers (lockstep and realtime), so the start order does not matter for the data.
* Shows progress (simulated time / duration, from the plant's log), waits until the plant has
  finished and the other nodes have stopped by themselves (they stop at the final step), then
  stops whatever is left with SIGINT (SIGTERM, SIGKILL after grace periods); the recorder is
  started first and stopped (SIGINT) last.
* If any node (or the recorder) fails (non-zero exit), the others are stopped and run_graph exits
  1 with the failing node's error line.  A node whose own summary reports success and whose
  teardown then hangs is ended by its watchdog (``TeardownWatchdog``: exit code 0, or 1 from the
  GIL-free backstop, with every thread's stack in its log): run_graph counts it as finished and
  says so in one warning line (``summary.json``: ``run.warnings``, ``nodes.<node>.teardown_hung``).
* Fault injection (HIL fault tests): ``--kill NODE@T`` sends SIGKILL to NODE ``T`` s (wall clock)
  after the plant has started stepping; ``--restart NODE@T`` starts it again (same command line;
  its log is ``<node>.restart<i>.log``).  A node killed on purpose is not a failure of the run
  (what the others do about it may be: a lockstep plant without its controller fails after
  ``sim.lockstep_timeout``); ``summary.json`` lists the faults (``run.faults``: action, node,
  time, wall-clock time) and the killed process as ``<node>.killed<i>``.
* A SIGKILLed process leaves its Fast DDS shared-memory segment (~0.5 MB) in ``/dev/shm``; before
  and after each run, run_graph removes the segments of dead processes
  (:func:`halfcar_ros.nodes.middleware.remove_zombie_segments`; ``run.shm_zombies_removed``).
* ``DIR`` gets ``<node>.log`` (each node's output), ``ros/`` (rcl's log files, unless
  ``ROS_LOG_DIR`` is set), ``<node>.summary.json`` (each node's summary),
  ``summary.json`` (the run and all summaries) and ``params.yaml`` (the effective parameters).
  With ``--record`` the recorder writes the bag into ``DIR`` and the logs and summaries go to
  ``DIR/logs``.

Recording hook: ``--record`` starts the ``recorder`` executable (halfcar_ros.nodes.recorder,
written by the bag engineer) with :func:`recorder_command`, waits for :data:`RECORDER_READY`
in its log, adds one subscriber to the plant's start-up wait, and stops it with SIGINT after
every other node has exited.  The default (``--record`` / ``--no-record`` not given) is to record
when the ``recorder`` executable is installed.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from halfcar_ros import stall_probe
from halfcar_ros.cli.common import OneLineParser, UsageError, run_main
from halfcar_ros.core.params import ALGORITHMS, MODES, ParamError, Params, dump_params_yaml
from halfcar_ros.core.roads import make_road, road_coverage_warning
from halfcar_ros.nodes.common import (
    FAULTHANDLER_TIMEOUT_LINE,
    SUMMARY_DIR_ENV,
    TEARDOWN_HUNG_TEXT,
    RosArgs,
    format_override,
    parse_value,
    prevalidate,
)
from halfcar_ros.nodes.middleware import remove_zombie_segments

PACKAGE = "halfcar_ros"
#: The graph's nodes in start order (the recorder, when on, is started before them).
NODES: tuple[str, ...] = ("power_monitor", "controller", "road_profile", "plant_simulator")
RECORDER = "recorder"
#: A line matching this in the recorder's output means it has subscribed and is recording.
RECORDER_READY = re.compile(r"(?i)\brecording\b")
RECORDER_READY_TIMEOUT_S = 30.0
#: Grace periods when stopping: after SIGINT, after SIGTERM [s].
SIGINT_GRACE_S = 10.0
SIGTERM_GRACE_S = 5.0
#: After the plant has finished, how long the other nodes get to finish by themselves [s].
FINISH_GRACE_S = 15.0
_PROGRESS = re.compile(r"progress t = ([0-9.]+)")
#: The plant's log line when it starts stepping (the time origin of --kill/--restart).
_PLANT_STARTED = re.compile(r"; starting\b")
#: Largest ROS_DOMAIN_ID: Fast DDS's port formula (7400 + 250 * id + offsets) must stay below 65536.
MAX_DOMAIN_ID = 232


def package_lib_dir() -> Path:
    """``<prefix>/lib/halfcar_ros``, where ``ros2 run`` looks for this package's executables."""
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_prefix
    except ImportError as exc:  # pragma: no cover - ament_index_python is a dependency of rclpy
        raise UsageError(f"ament_index_python is not installed ({exc})") from None
    try:
        prefix = get_package_prefix(PACKAGE)
    except (PackageNotFoundError, ValueError, KeyError, LookupError):
        raise UsageError(
            "package halfcar_ros not found in AMENT_PREFIX_PATH; build it with colcon and "
            "'source install/setup.bash' (or run 'make build')"
        ) from None
    return Path(prefix) / "lib" / PACKAGE


def executable(name: str) -> Path:
    """The file ``ros2 run halfcar_ros <name>`` runs; UsageError if it is missing."""
    exe = package_lib_dir() / name
    if not (exe.is_file() and os.access(exe, os.X_OK)):
        raise UsageError(f"executable '{exe}' not found; rebuild with colcon ('make build')")
    return exe


def default_domain_id() -> int:
    """``$HALFCAR_DOMAIN_ID`` or 50 + pid % 50 (so parallel runs rarely share a domain)."""
    env = os.environ.get("HALFCAR_DOMAIN_ID")
    if env:
        try:
            value = int(env)
        except ValueError:
            raise UsageError(f"HALFCAR_DOMAIN_ID='{env}': allowed: an integer 0..{MAX_DOMAIN_ID}") from None
        if not 0 <= value <= MAX_DOMAIN_ID:
            raise UsageError(f"HALFCAR_DOMAIN_ID={value}: allowed: an integer 0..{MAX_DOMAIN_ID}")
        return value
    return 50 + os.getpid() % 50


def recorder_command(exe: Path, params_file: Path, node_args: list[str], out_dir: Path) -> list[str]:
    """How the recorder is started (hook for the bag engineer's ``recorder``: ``output`` = the bag folder)."""
    return [str(exe), "--ros-args", "--params-file", str(params_file), *node_args, "-p", f"recorder:output:={out_dir}"]


@dataclass(frozen=True)
class Fault:
    """An injected fault: ``action`` ('kill' = SIGKILL, 'restart') of ``node`` at ``at_s`` after the plant started."""

    action: str
    node: str
    at_s: float


def parse_fault(action: str, text: str) -> Fault:
    """``NODE@SECONDS`` -> :class:`Fault`; UsageError naming what is allowed."""
    name, sep, at = text.partition("@")
    allowed = (*NODES, RECORDER) if action == "kill" else NODES
    if not sep or name not in allowed:
        raise UsageError(f"--{action} {text}: allowed: NODE@SECONDS with NODE one of {', '.join(allowed)}")
    try:
        seconds = float(at)
    except ValueError:
        seconds = float("nan")
    if not 0.0 <= seconds < float("inf"):
        raise UsageError(f"--{action} {text}: SECONDS must be a finite number >= 0")
    return Fault(action, name, seconds)


#: Signals that end a run cleanly (every node stopped, the bag closed, summary.json written).
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
_PR_SET_PDEATHSIG = 1


def _stop_with_parent() -> None:
    """In a child, before exec: SIGTERM it when run_graph dies (even by SIGKILL), so no node or
    recorder outlives the run (the children are in sessions of their own, away from the terminal's
    signals).  Linux only; elsewhere nothing happens."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


def hung_in_teardown(log_text: str) -> bool:
    """Whether a node's log shows its teardown watchdog ending it, after its summary line."""
    at = log_text.rfind("summary: ")
    if at < 0:
        return False
    after = log_text[at:]
    return TEARDOWN_HUNG_TEXT in after or FAULTHANDLER_TIMEOUT_LINE.search(after) is not None


@dataclass
class Proc:
    """One child process and its log."""

    name: str
    popen: subprocess.Popen[bytes]
    log_path: Path
    log: IO[bytes]
    started: float = field(default_factory=time.monotonic)
    command: list[str] = field(default_factory=list)
    killed: bool = False  # by an injected fault: its exit is not a failure of the run
    _read_pos: int = 0
    _teardown_verdict: bool | None = None

    def poll(self) -> int | None:
        return self.popen.poll()

    def read_new(self) -> str:
        """Text appended to the log since the last call."""
        try:
            with self.log_path.open("rb") as f:
                f.seek(self._read_pos)
                data = f.read()
        except OSError:
            return ""
        self._read_pos += len(data)
        return data.decode("utf-8", "replace")

    def hung_in_teardown(self) -> bool:
        """Whether the node's teardown watchdog ended it after its summary line (``TeardownWatchdog``)."""
        try:
            return hung_in_teardown(self.log_path.read_text("utf-8", "replace"))
        except OSError:
            return False

    def reported_exit_code(self) -> int | None:
        """The exit code in the node's own summary file (written before its teardown), if there is one."""
        try:
            summary = json.loads((self.log_path.parent / f"{self.name}.summary.json").read_text("utf-8"))
        except (OSError, ValueError):
            return None
        code = summary.get("exit_code") if isinstance(summary, dict) else None
        return code if isinstance(code, int) else None

    def succeeded(self) -> bool | None:
        """None while running; True for exit code 0, or for a node that reported success and whose
        teardown then hung (the watchdog ended it: everything it owed was out); else False."""
        code = self.poll()
        if code is None:
            return None
        if code == 0:
            return True
        if self._teardown_verdict is None:
            self._teardown_verdict = self.hung_in_teardown() and self.reported_exit_code() == 0
        return self._teardown_verdict

    def ended(self) -> str:
        """How the process ended: 'exited with code N' or 'was killed by SIGKILL (exit code -9)'."""
        code = self.poll()
        if code is not None and code < 0:
            try:
                name = signal.Signals(-code).name
            except ValueError:
                name = f"signal {-code}"
            return f"was killed by {name} (exit code {code})"
        return f"exited with code {code}"

    def error_line(self) -> str:
        """The node's error: its last ERROR/FATAL log line, else its last line with 'error' in it
        (a Python traceback's exception, say), else its last non-empty line."""
        try:
            lines = [ln.strip() for ln in self.log_path.read_text("utf-8", "replace").splitlines() if ln.strip()]
        except OSError:
            return "(no log)"
        for marker in ("[ERROR]", "[FATAL]"):
            for line in reversed(lines):
                if line.startswith(marker):
                    return line
        for line in reversed(lines):
            if "error" in line.lower() and not line.startswith("[INFO]"):
                return line
        return lines[-1] if lines else "(no output)"


def stop(procs: list[Proc], grace_int: float = SIGINT_GRACE_S, grace_term: float = SIGTERM_GRACE_S) -> None:
    """SIGINT every running process, then SIGTERM, then SIGKILL, waiting a grace period each time."""
    for sig, grace in ((signal.SIGINT, grace_int), (signal.SIGTERM, grace_term), (signal.SIGKILL, 5.0)):
        alive = [p for p in procs if p.poll() is None]
        if not alive:
            return
        for p in alive:
            with contextlib.suppress(ProcessLookupError):
                p.popen.send_signal(sig)
        deadline = time.monotonic() + grace
        while time.monotonic() < deadline and any(p.poll() is None for p in alive):
            time.sleep(0.05)


class Progress:
    """Prints simulated time against the duration (a rewritten line on a terminal, else every second)."""

    def __init__(self, duration: float, quiet: bool) -> None:
        self.duration = duration
        self.quiet = quiet
        self.tty = sys.stdout.isatty()
        self.last = -1.0

    def update(self, t: float) -> None:
        if self.quiet or t <= self.last:
            return
        self.last = t
        text = f"[run_graph] t = {t:.1f} / {self.duration:g} s"
        if self.tty:
            print("\r" + text, end="", flush=True)
        else:
            print(text, flush=True)

    def end(self) -> None:
        if self.tty and not self.quiet and self.last >= 0:
            print(flush=True)


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="run_graph", description="Run the halfcar_ros node graph, one process per node, as ros2 run starts them."
    )
    parser.add_argument("--params", required=True, help="ROS 2 params file (e.g. config/halfcar.yaml)")
    parser.add_argument("--controller", choices=ALGORITHMS, help="controller.algorithm (default: the params file's)")
    parser.add_argument("--mode", choices=MODES, help="sim.mode (default: the params file's)")
    parser.add_argument("--duration", type=float, help="sim.duration [s] (default: the params file's)")
    parser.add_argument("--out", required=True, help="output folder (must not exist)")
    parser.add_argument(
        "--domain-id",
        type=int,
        help="ROS_DOMAIN_ID of the run (default: $HALFCAR_DOMAIN_ID, else from the pid, 50..99; an exported "
        "ROS_DOMAIN_ID is not used: every run gets its own)",
    )
    parser.add_argument(
        "-p",
        "--param",
        action="append",
        default=[],
        metavar="[NODE:]NAME:=VALUE",
        help="parameter override for every node, or with NODE: for that node only (e.g. "
        "plant_simulator:clock_publish_every:=1); repeatable",
    )
    parser.add_argument(
        "--record",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="start the recorder (default: if installed)",
    )
    parser.add_argument(
        "--extra-subscribers",
        type=int,
        default=0,
        help="further /halfcar/state subscribers the plant waits for before step 0 (e.g. a test's observer)",
    )
    parser.add_argument(
        "--fifo-priority",
        type=int,
        default=None,
        help="run the plant and the controller under SCHED_FIFO at this priority (0: off; default: the "
        "nodes' own, i.e. plant 50 and controller 49 in realtime where permitted)",
    )
    parser.add_argument(
        "--kill",
        action="append",
        default=[],
        metavar="NODE@SECONDS",
        help="fault injection: SIGKILL NODE this long after the plant started stepping (repeatable)",
    )
    parser.add_argument(
        "--restart",
        action="append",
        default=[],
        metavar="NODE@SECONDS",
        help="fault injection: start NODE again (after a --kill) this long after the plant started (repeatable)",
    )
    parser.add_argument(
        "--stall-probe",
        action="store_true",
        help="realtime: run a SCHED_FIFO 99 stall probe on every CPU and say which of the plant's deadline "
        "misses coincided with a machine stall (summary.json: machine_stalls)",
    )
    parser.add_argument("--timeout", type=float, help="wall-clock limit of the whole run [s]")
    parser.add_argument("--quiet", action="store_true", help="no progress output")
    return parser


def effective_params(args: argparse.Namespace) -> tuple[Params, dict[str, object]]:
    """The validated parameters of the run and the overrides that produce them from the file."""
    overrides: dict[str, object] = {}
    for item in args.param:
        name, sep, text = item.partition(":=")
        if not sep or not name or not text:
            raise UsageError(f"-p {item}: expected NAME:=VALUE or NODE:NAME:=VALUE (a value after :=)")
        node, colon, local_name = name.rpartition(":")
        if colon:
            if node not in (*NODES, RECORDER) or not local_name:
                raise UsageError(f"-p {item}: NODE:NAME:=VALUE needs NODE one of {', '.join((*NODES, RECORDER))}")
            args.node_params.setdefault(node, {})[local_name] = parse_value(text)
            continue
        overrides[name] = parse_value(text)
    if args.controller:
        overrides["controller.algorithm"] = args.controller
    if args.mode:
        overrides["sim.mode"] = args.mode
    if args.duration is not None:
        overrides["sim.duration"] = float(args.duration)
    # Validate exactly what each node will see (/** plus its own section, node-local parameters
    # such as the controller's 'algorithm' alias included); the run is described by the plant's view.
    views: dict[str, Params] = {}
    for name in NODES:
        ros_args = RosArgs([args.params], {}, {name: {**overrides, **node_overrides(name, args)}})
        views[name] = prevalidate(name, ros_args)[0]
    if args.record is not False:
        import halfcar_ros.nodes.recorder  # noqa: F401  (registers the recorder's own parameters)

        recorder_args = RosArgs([args.params], {}, {RECORDER: {**overrides, **node_overrides(RECORDER, args)}})
        prevalidate(RECORDER, recorder_args)  # its compression, flush_interval, ... before anything starts
    algorithm = views["controller"].controller.algorithm  # the law the controller node will run
    return views["plant_simulator"].with_values(**{"controller.algorithm": algorithm}), overrides


def node_overrides(name: str, args: argparse.Namespace) -> dict[str, object]:
    """Overrides given to one node only (its node-local parameters, ``-p NODE:NAME:=VALUE``)."""
    extra: dict[str, object] = dict(getattr(args, "node_params", {}).get(name, {}))
    if name == "controller" and args.controller:
        extra["algorithm"] = args.controller  # wins over an 'algorithm' alias in the params file
    if args.fifo_priority is not None and name in ("plant_simulator", "controller"):
        extra["sched_fifo_priority"] = args.fifo_priority
    return extra


def main_impl(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    args.node_params = {}
    params_file = Path(args.params).resolve()
    if args.fifo_priority is not None and not 0 <= args.fifo_priority <= 99:
        raise UsageError(f"--fifo-priority {args.fifo_priority}: allowed: an integer 0..99")
    if args.timeout is not None and not 0.0 < args.timeout < float("inf"):
        raise UsageError(f"--timeout {args.timeout:g}: allowed: a finite number of seconds > 0")
    if args.extra_subscribers < 0:
        raise UsageError(f"--extra-subscribers {args.extra_subscribers}: allowed: an integer >= 0")
    try:
        params, overrides = effective_params(args)
        road_warning = road_coverage_warning(make_road(params), params)  # reads and checks a CSV road file
    except ParamError as exc:
        raise ParamError(exc.source.replace(str(params_file), args.params), exc.param, exc.message) from None
    if args.stall_probe and params.sim.mode != "realtime":
        raise UsageError("--stall-probe: allowed in realtime runs only (a lockstep run has no deadlines)")
    if args.stall_probe and (args.fifo_priority or 0) >= stall_probe.PROBE_PRIORITY:
        raise UsageError(
            f"--fifo-priority {args.fifo_priority} with --stall-probe: allowed: below {stall_probe.PROBE_PRIORITY}, "
            "the probes' priority (else the graph itself would hold them off)"
        )
    out = Path(args.out)
    if out.exists():
        raise UsageError(f"--out {out} already exists; choose a new folder")
    if not out.parent.exists():
        raise UsageError(f"--out {out}: parent folder {out.parent} does not exist")
    if not out.parent.is_dir():
        raise UsageError(f"--out {out}: {out.parent} is not a folder")
    if not os.access(out.parent, os.W_OK):
        raise UsageError(f"--out {out}: parent folder {out.parent} is not writable")
    faults = [parse_fault("kill", text) for text in args.kill] + [parse_fault("restart", t) for t in args.restart]
    domain_id = args.domain_id if args.domain_id is not None else default_domain_id()
    if not 0 <= domain_id <= MAX_DOMAIN_ID:
        raise UsageError(f"--domain-id {domain_id}: allowed: an integer 0..{MAX_DOMAIN_ID}")
    lib = package_lib_dir()
    exes = {name: executable(name) for name in NODES}
    record = args.record
    if record is None:
        record = (lib / RECORDER).is_file() and os.access(lib / RECORDER, os.X_OK)
    if record:
        exes[RECORDER] = executable(RECORDER)

    # Logs: DIR itself, or (recording: the recorder owns DIR) a temporary folder moved to DIR/logs.
    try:
        log_dir = Path(tempfile.mkdtemp(prefix="run_graph_", dir=out.parent)) if record else out
        if not record:
            out.mkdir()
    except OSError as exc:  # e.g. root under /proc, a read-only file system
        raise UsageError(f"--out {out}: cannot create a folder in {out.parent} ({exc.strerror})") from None
    (log_dir / "params.yaml").write_text(dump_params_yaml(params), encoding="utf-8")

    env = dict(os.environ)
    env.update(
        ROS_DOMAIN_ID=str(domain_id),
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        PYTHONUNBUFFERED="1",
        RCUTILS_COLORIZED_OUTPUT="0",
        **{SUMMARY_DIR_ENV: str(log_dir)},
    )
    # rcl's own log files go with the run (DIR/logs/ros) instead of piling up in ~/.ros/log
    env.setdefault("ROS_LOG_DIR", str(log_dir / "ros"))

    # Overrides are given node by node (-p node:name:=value): rcl lets a node's own section of the
    # params file win over a plain -p, and run_graph's options must win over the file.
    def node_args(node: str) -> list[str]:
        out: list[str] = []
        for key, value in {**overrides, **node_overrides(node, args)}.items():
            out += ["-p", f"{node}:{key}:={format_override(value)}"]
        return out

    # state subscribers: controller, power_monitor (+ road_profile in realtime; in lockstep it paces on /clock)
    wait_for = (2 if params.sim.mode == "lockstep" else 3) + (1 if record else 0) + max(0, args.extra_subscribers)
    duration = params.sim.duration
    timeout = args.timeout if args.timeout is not None else 120.0 + 20.0 * duration
    if not args.quiet:
        print(
            f"[run_graph] {params.sim.mode}, controller {params.controller.algorithm}, {duration:g} s at "
            f"{params.sim.rate_hz:g} Hz, ROS_DOMAIN_ID={domain_id}, record {'on' if record else 'off'}, out {out}",
            flush=True,
        )

    if road_warning is not None:
        print(f"run_graph: warning: {road_warning}", file=sys.stderr, flush=True)
    procs: list[Proc] = []
    started = time.monotonic()
    cleanups = [remove_zombie_segments()]  # what earlier killed processes left in /dev/shm
    progress = Progress(duration, args.quiet)
    failure: str | None = None
    interrupted = False

    def launch(name: str, command: list[str], log_name: str | None = None) -> Proc:
        log_path = log_dir / f"{log_name or name}.log"
        log = log_path.open("wb")
        popen = subprocess.Popen(
            command,
            stdout=log,
            stderr=subprocess.STDOUT,
            env=env,
            start_new_session=True,
            preexec_fn=_stop_with_parent,
        )
        proc = Proc(name, popen, log_path, log, command=command)
        procs.append(proc)
        return proc

    previous = {sig: signal.getsignal(sig) for sig in STOP_SIGNALS}
    on_terminal = [fd for fd in (1, 2) if os.isatty(fd)]

    def on_signal(signum: int, _frame: object) -> None:
        nonlocal interrupted
        interrupted = True
        if signum == signal.SIGHUP:  # the terminal is gone: writing to it would fail (EIO) mid-clean-up
            devnull = os.open(os.devnull, os.O_WRONLY)
            for fd in on_terminal:  # (a hung-up terminal is no longer a tty for isatty: decided at start)
                with contextlib.suppress(OSError):
                    os.dup2(devnull, fd)
            os.close(devnull)

    for sig in STOP_SIGNALS:  # a closed terminal (SIGHUP) ends the run as cleanly as Ctrl-C
        signal.signal(sig, on_signal)
    recorder: Proc | None = None
    probes: list[tuple[subprocess.Popen[bytes], Path]] = []
    injector = FaultInjector(faults, procs, launch)
    try:
        if record:
            recorder = launch(RECORDER, recorder_command(exes[RECORDER], params_file, node_args(RECORDER), out))
            failure = wait_ready(recorder, lambda: interrupted)
        if failure is None and args.stall_probe:
            start_stall_probes(log_dir, env, probes)
        if failure is None:
            for name in NODES:
                extra = ["-p", f"{name}:wait_for_subscribers:={wait_for}"] if name == "plant_simulator" else []
                launch(
                    name, [str(exes[name]), "--ros-args", "--params-file", str(params_file), *node_args(name), *extra]
                )
            failure = supervise(
                [p for p in procs if p is not recorder],
                progress,
                timeout,
                started,
                lambda: interrupted,
                injector,
                observers=[recorder] if recorder is not None else [],
            )
    finally:
        progress.end()
        graph = [p for p in procs if p is not recorder]
        stop(graph)
        stop_stall_probes(probes)
        if recorder is not None:
            stop([recorder])
            if failure is None and recorder.succeeded() is False and not recorder.killed:
                failure = f"recorder {recorder.ended()}: {recorder.error_line()}"
        for p in procs:
            p.log.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if interrupted and failure is None:
        failure = "interrupted"
    final_dir = log_dir
    if record:
        final_dir = out / "logs" if out.is_dir() else out
        final_dir.mkdir(parents=True, exist_ok=True)
        for item in log_dir.iterdir():
            shutil.move(str(item), final_dir / item.name)
        with contextlib.suppress(OSError):
            log_dir.rmdir()
    cleanups.append(remove_zombie_segments())  # this run's killed processes (every process has ended)
    shm = {"segments": sum(c.removed for c in cleanups), "freed_bytes": sum(c.freed_bytes for c in cleanups)}
    if shm["segments"] and not args.quiet:
        print(
            f"[run_graph] removed {shm['segments']} shared-memory segments of dead processes from /dev/shm "
            f"({shm['freed_bytes'] / 1e6:.1f} MB)",
            flush=True,
        )
    notices = [f"--{f.action} {f.node}@{f.at_s:g} did not happen: the run ended first" for f in injector.pending]
    if road_warning is not None:
        notices.insert(0, road_warning)
    summary = write_run_summary(
        final_dir,
        params,
        procs,
        domain_id,
        record,
        time.monotonic() - started,
        failure,
        injector.done,
        shm,
        notices,
        [final_dir / path.name for _, path in probes] if args.stall_probe else None,
    )
    for warning in summary["run"]["warnings"]:
        print(f"run_graph: warning: {warning}", file=sys.stderr, flush=True)
    if not args.quiet:
        for name in (*NODES, RECORDER):
            node = summary["nodes"].get(name)
            if node is not None and "summary_line" in node:
                print(f"[run_graph] {name}: {node['summary_line']}", flush=True)
    stalls = summary.get("machine_stalls")
    if stalls is not None and not args.quiet:
        print(f"[run_graph] {stall_text(stalls)}", flush=True)
    if failure is not None:
        print(f"run_graph: error: {failure}", file=sys.stderr, flush=True)
        return 130 if failure == "interrupted" else 1
    if not args.quiet:
        print(f"[run_graph] done in {time.monotonic() - started:.1f} s; results in {out}", flush=True)
    return 0


#: How long stop_stall_probes waits for a probe to say it is ready before it stops it [s].
PROBE_READY_TIMEOUT_S = 5.0


def start_stall_probes(
    folder: Path, env: Mapping[str, str], probes: list[tuple[subprocess.Popen[bytes], Path]]
) -> None:
    """One :mod:`halfcar_ros.stall_probe` per CPU of this process, each writing ``stall_probe.cpu<N>.json``
    (its output in ``stall_probe.cpu<N>.log``), appended to ``probes`` as they start."""
    for cpu in sorted(os.sched_getaffinity(0)):
        path = folder / f"stall_probe.cpu{cpu}.json"
        with path.with_suffix(".log").open("wb") as log:
            popen = subprocess.Popen(
                [sys.executable, "-m", "halfcar_ros.stall_probe", "--cpu", str(cpu), "--out", str(path)],
                stdout=log,
                stderr=subprocess.STDOUT,
                env=dict(env),
                start_new_session=True,
                preexec_fn=_stop_with_parent,
            )
        probes.append((popen, path))


def stop_stall_probes(probes: Sequence[tuple[subprocess.Popen[bytes], Path]], grace: float = 5.0) -> None:
    """SIGTERM every probe once it is ready (then it writes its file) and wait; SIGKILL one that
    does not end.  A run stopped right after the start waits up to PROBE_READY_TIMEOUT_S for them."""
    deadline = time.monotonic() + PROBE_READY_TIMEOUT_S
    for popen, path in probes:
        log = path.with_suffix(".log")
        while popen.poll() is None and time.monotonic() < deadline:
            with contextlib.suppress(OSError):
                if stall_probe.READY_LINE in log.read_text("utf-8", "replace"):
                    break
            time.sleep(0.01)
    for popen, _ in probes:
        with contextlib.suppress(ProcessLookupError):
            popen.terminate()
    for popen, _ in probes:
        try:
            popen.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            popen.kill()
            popen.wait()


def machine_stalls(plant: Mapping[str, Any], probe_files: Sequence[Path], warnings: list[str]) -> dict[str, Any]:
    """The plant's deadline-miss episodes against the stall probes' gaps (:func:`stall_probe.attribute`).

    Without the plant's loop figures (it was killed, or the run never started) the miss figures
    are None (``plant_summary``: false); so are the attribution's without a valid probe record at
    SCHED_FIFO.
    """
    records = []
    for path in probe_files:
        log = path.with_suffix(".log").name
        try:
            record = json.loads(path.read_text("utf-8"))
        except (OSError, ValueError) as exc:
            warnings.append(f"stall probe: {path.name} unreadable ({exc.__class__.__name__}); see {log}")
            continue
        problem = stall_probe.record_problem(record)
        if problem is not None:
            warnings.append(f"stall probe: {path.name} left out: {problem}")
            continue
        records.append(record)
    weak = [r.get("scheduling") for r in records if not stall_probe.at_top_priority(r)]
    if weak:
        warnings.append(
            f"stall probe: not under SCHED_FIFO ({weak[0]}): its gaps include the guest's own scheduling, so no "
            "miss is attributed"
        )
    ticks = plant.get("ticks")
    if not (stall_probe.is_finite_number(ticks) and ticks > 0):
        out = stall_probe.attribute([], records)
        for key in ("episodes", "misses", "episodes_in_machine_stalls", "misses_in_machine_stalls"):
            out[key] = None
        out.update(misses_outside_machine_stalls=None, plant_summary=False)
        return out
    lo, hi = plant.get("loop_perf_from"), plant.get("loop_perf_to")
    finite = stall_probe.is_finite_number(lo) and stall_probe.is_finite_number(hi)
    loop = (float(lo), float(hi)) if finite else None
    windows = plant.get("deadline_miss_windows") or []
    out = stall_probe.attribute(windows, records, loop)
    out["plant_summary"] = True
    episodes = plant.get("deadline_miss_episodes")
    out["all_episodes_listed"] = episodes is None or episodes == len(windows)
    out["deadline_miss_fraction"] = plant.get("deadline_miss_fraction")
    outside = out["misses_outside_machine_stalls"]
    out["deadline_miss_fraction_outside_machine_stalls"] = outside / ticks if outside is not None else None
    return out


def stall_text(stalls: Mapping[str, Any]) -> str:
    """One line: the machine stalls the probes saw, the plant's deadline misses and how many of
    them fell in machine stalls."""

    def n(count: int, what: str) -> str:
        return f"{count} {what}{'' if count == 1 else 's'}"

    text = (
        f"stall probe: {n(stalls['gaps'], 'machine stall')} seen on {n(len(stalls['probes']), 'CPU')} "
        f"(longest {stalls['gap_max_ms']:.1f} ms)"
    )
    if not stalls.get("plant_summary", True):
        return text + "; no plant summary, so no deadline misses to set against them"
    text += f"; plant deadline misses {stalls['misses']}"
    if stalls["misses"]:
        text += f" in {n(stalls['episodes'], 'episode')}"
    inside = stalls.get("misses_in_machine_stalls")
    if inside is None:
        return text + " (not attributed: no probe ran at SCHED_FIFO)"
    if stalls["misses"]:
        text += f", {inside} of them ({n(stalls['episodes_in_machine_stalls'], 'episode')}) during a machine stall"
    outside = stalls.get("deadline_miss_fraction_outside_machine_stalls")
    if isinstance(outside, float):
        text += f"; outside machine stalls {100 * outside:.3f} % of ticks"
    if not stalls.get("all_episodes_listed", True):
        text += " (only the first episodes were listed)"
    return text


def wait_ready(recorder: Proc, interrupted: Any) -> str | None:
    """Wait until the recorder says it is recording; an error text if it fails or times out."""
    deadline = time.monotonic() + RECORDER_READY_TIMEOUT_S
    seen = ""
    while time.monotonic() < deadline:
        seen += recorder.read_new()
        if RECORDER_READY.search(seen):
            return None
        code = recorder.poll()
        if code is not None:
            return f"recorder {recorder.ended()} before recording: {recorder.error_line()}"
        if interrupted():
            return "interrupted"
        time.sleep(0.05)
    return f"recorder did not report 'recording' within {RECORDER_READY_TIMEOUT_S:g} s"


class FaultInjector:
    """Carries out the ``--kill``/``--restart`` faults, timed from the plant's start of stepping."""

    def __init__(self, faults: list[Fault], procs: list[Proc], launch: Any) -> None:
        self.pending = sorted(faults, key=lambda f: f.at_s)
        self.procs = procs
        self.launch = launch
        self.origin: float | None = None
        self.done: list[dict[str, Any]] = []
        self.restarts: dict[str, int] = {}

    def plant_started(self) -> None:
        if self.origin is None:
            self.origin = time.monotonic()

    def poll(self, graph: list[Proc]) -> None:
        if self.origin is None:
            return
        elapsed = time.monotonic() - self.origin
        while self.pending and self.pending[0].at_s <= elapsed:
            fault = self.pending.pop(0)
            entry: dict[str, Any] = {"action": fault.action, "node": fault.node, "at_s": round(elapsed, 4),
                                     "planned_s": fault.at_s, "wall_time": time.time()}  # fmt: skip
            current = [p for p in self.procs if p.name == fault.node and p.poll() is None]
            if fault.action == "kill":
                for p in current:
                    p.killed = True
                    with contextlib.suppress(ProcessLookupError):
                        p.popen.send_signal(signal.SIGKILL)
                    entry["pid"] = p.popen.pid
                if not current:
                    entry["note"] = "not running"
            elif current:
                entry["note"] = "still running; not restarted"
            else:
                old = next(p for p in self.procs if p.name == fault.node)
                i = self.restarts[fault.node] = self.restarts.get(fault.node, 0) + 1
                new = self.launch(fault.node, old.command, f"{fault.node}.restart{i}")
                graph.append(new)
                entry["pid"] = new.popen.pid
            self.done.append(entry)
            what = {"kill": "SIGKILL", "restart": "restart"}.get(fault.action, fault.action)
            detail = f" (pid {entry['pid']})" if "pid" in entry else f" ({entry.get('note', '')})"
            print(f"[run_graph] fault: {what} {fault.node}{detail} {elapsed:.2f} s after the plant started", flush=True)


def supervise(
    graph: list[Proc],
    progress: Progress,
    timeout: float,
    started: float,
    interrupted: Any,
    injector: FaultInjector | None = None,
    observers: Sequence[Proc] = (),
) -> str | None:
    """Watch the graph until it has finished; the failure text, or None for a complete run.

    ``observers`` (the recorder) are not waited for, but one that fails fails the run.
    """
    plant = next(p for p in graph if p.name == "plant_simulator")
    plant_done_at: float | None = None
    tail = ""
    while True:
        if interrupted():
            return "interrupted"
        text = plant.read_new()
        if injector is not None:
            if _PLANT_STARTED.search(tail + text):
                injector.plant_started()
            tail = (tail + text)[-80:]
            injector.poll(graph)
        for match in _PROGRESS.finditer(text):
            progress.update(float(match.group(1)))
        for p in (*graph, *observers):
            if p.succeeded() is False and not p.killed:
                return f"{p.name} {p.ended()}: {p.error_line()}"
        if plant.succeeded() and plant_done_at is None:
            plant_done_at = time.monotonic()
        if all(p.poll() is not None for p in graph):
            return None
        if plant_done_at is not None and time.monotonic() - plant_done_at > FINISH_GRACE_S:
            waiting = [p.name for p in graph if p.poll() is None]
            return f"the plant finished but {', '.join(waiting)} did not stop within {FINISH_GRACE_S:g} s"
        if time.monotonic() - started > timeout:
            return f"the run did not finish within {timeout:g} s (--timeout)"
        time.sleep(0.05)


_SUMMARY_LINE = re.compile(r"summary: (.*)$")


def write_run_summary(
    folder: Path,
    params: Params,
    procs: list[Proc],
    domain_id: int,
    record: bool,
    wall_s: float,
    failure: str | None,
    faults: list[dict[str, Any]] | None = None,
    shm_removed: dict[str, int] | None = None,
    notices: list[str] | None = None,
    stall_probes: list[Path] | None = None,
) -> dict[str, Any]:
    """``summary.json``: the run and every node's summary (its JSON file and its summary log line).

    A process killed by an injected fault writes no summary: it is listed as ``<node>.killed<i>``
    (exit code, pid, log); ``<node>`` is the instance that ran to the end (e.g. the restarted one).
    """
    nodes: dict[str, Any] = {}
    killed: dict[str, int] = {}
    warnings: list[str] = list(notices or [])
    for p in procs:
        entry: dict[str, Any] = {"exit_code": p.poll()}
        key = p.name
        if p.killed:
            killed[p.name] = killed.get(p.name, 0) + 1
            key = f"{p.name}.killed{killed[p.name]}"
            entry.update(killed=True, pid=p.popen.pid, log=p.log_path.name)
        path = folder / f"{p.name}.summary.json"
        if path.is_file() and not p.killed:
            with contextlib.suppress(ValueError, OSError):
                entry.update(json.loads(path.read_text("utf-8")))
        entry["process_exit_code"] = p.poll()  # "exit_code" is the node's own (its summary file), if any
        log = folder / p.log_path.name
        if log.is_file():
            text = log.read_text("utf-8", "replace")
            for line in text.splitlines():
                match = _SUMMARY_LINE.search(line)
                if match:
                    entry["summary_line"] = match.group(1)
            if not p.killed and hung_in_teardown(text):
                entry["teardown_hung"] = True
                warnings.append(
                    f"{p.name}: its teardown hung after its summary; its watchdog ended the process "
                    f"(exit code {p.poll()}; see {log.name})"
                )
        if p.killed and p.name == RECORDER:
            warnings.append(
                f"the recorder was killed (injected fault): the bag is incomplete; run bag_repair {folder.parent}"
            )
        holds = entry.get("road_holds") if p.name == "plant_simulator" else None
        if isinstance(holds, int) and holds > 0:
            warnings.append(
                f"plant_simulator: the road row was late on {holds} steps, and the road was held (frozen at the "
                "newest row) over them (road_holds)"
            )
        nodes[key] = entry
    summary = {
        "run": {
            "mode": params.sim.mode,
            "controller": params.controller.algorithm,
            "duration_s": params.sim.duration,
            "rate_hz": params.sim.rate_hz,
            "steps": params.sim.steps,
            "params_file": params.source,
            "domain_id": domain_id,
            "record": record,
            "wall_time_s": round(wall_s, 3),
            "ok": failure is None,
            "error": failure,
            "faults": faults or [],
            "warnings": warnings,
            # Fast DDS segments of dead processes removed from /dev/shm, before and after the run
            "shm_zombies_removed": shm_removed or {"segments": 0, "freed_bytes": 0},
        },
        "nodes": nodes,
    }
    if stall_probes is not None:
        summary["machine_stalls"] = machine_stalls(nodes.get("plant_simulator", {}), stall_probes, warnings)
    (folder / "summary.json").write_text(json.dumps(summary, indent=1) + "\n", encoding="utf-8")
    return summary


def main(argv: list[str] | None = None) -> None:
    run_main(main_impl, argv)


if __name__ == "__main__":
    main()
