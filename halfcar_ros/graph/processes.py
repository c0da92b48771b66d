"""The run's child processes: found as ``ros2 run`` finds them, started with their logs, stopped in stages.

Each node is started exactly as ``ros2 run halfcar_ros <node>`` would start it, in a session of
its own (away from the terminal's signals) and ended with ``run_graph`` even if that is SIGKILLed
(``PR_SET_PDEATHSIG``).  What a node reports (summary, events) comes from its files
(:mod:`halfcar_ros.nodes.reports`); its log is read only for a crash's last words and for the
teardown watchdog's lines, whose texts are defined in :mod:`halfcar_ros.nodes.teardown`.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import subprocess
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from halfcar_ros.cli.common import UsageError
from halfcar_ros.graph.busy import EXTENSION_S, BusyWatch, waited_text
from halfcar_ros.nodes.reports import read_summary
from halfcar_ros.nodes.teardown import FAULTHANDLER_TIMEOUT_LINE, TEARDOWN_HUNG_TEXT

PACKAGE = "halfcar_ros"
#: Grace periods when stopping: after SIGINT, after SIGTERM [s].
SIGINT_GRACE_S = 10.0
SIGTERM_GRACE_S = 5.0
_PR_SET_PDEATHSIG = 1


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


def installed(name: str) -> bool:
    """Whether ``ros2 run halfcar_ros <name>`` would find an executable."""
    exe = package_lib_dir() / name
    return exe.is_file() and os.access(exe, os.X_OK)


def executable(name: str) -> Path:
    """The file ``ros2 run halfcar_ros <name>`` runs; UsageError if it is missing."""
    exe = package_lib_dir() / name
    if not installed(name):
        raise UsageError(f"executable '{exe}' not found; rebuild with colcon ('make build')")
    return exe


def stop_with_parent() -> None:
    """In a child, before exec: SIGTERM it when run_graph dies (even by SIGKILL), so no node or
    recorder outlives the run.  Linux only; elsewhere nothing happens."""
    try:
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
    #: the graph nodes the process runs (a composed process runs several; each writes its own summary)
    hosts: tuple[str, ...] = ()
    _teardown_verdict: bool | None = None

    def __post_init__(self) -> None:
        if not self.hosts:
            self.hosts = (self.name,)

    def poll(self) -> int | None:
        return self.popen.poll()

    def log_text(self) -> str:
        try:
            return self.log_path.read_text("utf-8", "replace")
        except OSError:
            return ""

    def reported_exit_code(self) -> int | None:
        """The worst exit code in its nodes' own summary files (written before the teardown); None if one is missing."""
        codes = []
        for node in self.hosts:
            summary = read_summary(self.log_path.parent, node)
            code = summary.get("exit_code") if summary is not None else None
            if not isinstance(code, int):
                return None
            codes.append(code)
        return max(codes)

    def succeeded(self) -> bool | None:
        """None while running; True for exit code 0, or for a node that reported success and whose
        teardown then hung (the watchdog ended it: everything it owed was out); else False."""
        code = self.poll()
        if code is None:
            return None
        if code == 0:
            return True
        if self._teardown_verdict is None:
            self._teardown_verdict = hung_in_teardown(self.log_text()) and self.reported_exit_code() == 0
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
        """The node's error: its summary's, else its last ERROR/FATAL log line, else its last line with
        'error' in it (a Python traceback's exception, say), else its last non-empty line."""
        for node in self.hosts:
            summary = read_summary(self.log_path.parent, node)
            if summary is not None and summary.get("error"):
                return f"[ERROR] {summary['error']}"
        lines = [ln.strip() for ln in self.log_text().splitlines() if ln.strip()]
        if not lines and not self.log_path.exists():
            return "(no log)"
        for marker in ("[ERROR]", "[FATAL]"):
            for line in reversed(lines):
                if line.startswith(marker):
                    return line
        for line in reversed(lines):
            if "error" in line.lower() and not line.startswith("[INFO]"):
                return line
        return lines[-1] if lines else "(no output)"


def launch(
    name: str,
    command: list[str],
    log_path: Path,
    env: Mapping[str, str],
    procs: list[Proc] | None = None,
    hosts: tuple[str, ...] = (),
) -> Proc:
    """Start ``command`` with its output in ``log_path`` (appended to ``procs``)."""
    log = log_path.open("wb")
    popen = subprocess.Popen(
        command,
        stdout=log,
        stderr=subprocess.STDOUT,
        env=dict(env),
        start_new_session=True,
        preexec_fn=stop_with_parent,
    )
    proc = Proc(name, popen, log_path, log, command=command, hosts=hosts)
    if procs is not None:
        procs.append(proc)
    return proc


def stop(
    procs: Sequence[Proc],
    grace_int: float = SIGINT_GRACE_S,
    grace_term: float = SIGTERM_GRACE_S,
    notices: list[str] | None = None,
) -> None:
    """SIGINT every running process, then SIGTERM, then SIGKILL, waiting a grace period each time.

    A process still working when the SIGINT grace ends (a recorder writing its queue:
    :class:`~halfcar_ros.graph.busy.BusyWatch`) is waited for up to ``busy.EXTENSION_S`` longer,
    with a line in ``notices`` (:func:`~halfcar_ros.graph.busy.waited_text`), before it gets SIGTERM.
    """
    for sig, grace in ((signal.SIGINT, grace_int), (signal.SIGTERM, grace_term), (signal.SIGKILL, 5.0)):
        alive = [p for p in procs if p.poll() is None]
        if not alive:
            return
        for p in alive:
            with contextlib.suppress(ProcessLookupError):
                p.popen.send_signal(sig)
        watch = BusyWatch()
        sent = time.monotonic()
        extended: set[str] = set()
        while any(p.poll() is None for p in alive):
            running = [p for p in alive if p.poll() is None]
            if sig == signal.SIGINT:
                watch.sample([p.popen.pid for p in running])
            late = time.monotonic() - sent - grace
            if late >= 0:
                working = [p.name for p in running if watch.busy(p.popen.pid)] if sig == signal.SIGINT else []
                if not working or late > EXTENSION_S:
                    break
                extended.update(working)
            time.sleep(0.05)
        if extended and notices is not None:
            notices.append(waited_text(sorted(extended), time.monotonic() - sent, "its SIGINT", grace))
