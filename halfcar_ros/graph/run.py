"""Carrying out a :class:`~halfcar_ros.graph.plan.RunPlan`: launch, supervise, stop, report.

Order: [recorder, until it records], [stall probes], power_monitor, controller, road_profile,
plant_simulator (the plant waits for its subscribers, so the order does not matter for the data).
With an external controller (:mod:`halfcar_ros.graph.external`) there is no controller to start:
the plant is started once the user's controller matches, and the run's --timeout counts from then.
The run ends when the plant has finished and the others have stopped by themselves; whatever is
left is stopped with SIGINT (SIGTERM, SIGKILL after grace periods), the recorder last.  A node
that fails ends the run (exit 1, its error line).  SIGINT, SIGTERM and SIGHUP of ``run_graph``
end the run as cleanly (every node stopped, the bag closed, ``summary.json`` written).
``--two-hosts``: the link is made before the first process starts and removed after the last one
has stopped (:mod:`halfcar_ros.graph.two_hosts`), its faults carried out on the faults' clock
(:mod:`halfcar_ros.graph.link_schedule`).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import TracebackType
from typing import Any

from halfcar_ros.cli.common import UsageError
from halfcar_ros.core.params import dump_params_yaml
from halfcar_ros.graph.external import ExternalController, say_contract
from halfcar_ros.graph.faults import FaultInjector
from halfcar_ros.graph.link_capacity import link_verdict
from halfcar_ros.graph.link_schedule import LinkSchedule
from halfcar_ros.graph.machine_stalls import stall_text, start_stall_probes, stop_stall_probes
from halfcar_ros.graph.netns import LinkError
from halfcar_ros.graph.plan import NODES, RunPlan
from halfcar_ros.graph.processes import Proc, launch, stop
from halfcar_ros.graph.summary import RunRecord, cpu_text, write_run_summary
from halfcar_ros.graph.supervise import Progress, supervise, wait_ready
from halfcar_ros.graph.two_hosts import TwoHosts
from halfcar_ros.nodes.middleware import ShmCleanup, remove_zombie_segments
from halfcar_ros.nodes.names import RECORDER
from halfcar_ros.nodes.reports import SUMMARY_DIR_ENV, read_summary

#: Signals that end a run cleanly.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class StopSignals:
    """While active, SIGINT / SIGTERM / SIGHUP set :attr:`interrupted` instead of ending run_graph.

    On SIGHUP (the terminal is gone) the terminal's file descriptors are pointed at /dev/null, so
    that the clean-up's output does not fail with EIO.
    """

    def __init__(self) -> None:
        self.interrupted = False
        self._previous: dict[int, Any] = {}
        self._on_terminal = [fd for fd in (1, 2) if os.isatty(fd)]  # decided now: a hung-up tty is no tty

    def __call__(self) -> bool:
        return self.interrupted

    def _on_signal(self, signum: int, _frame: object) -> None:
        self.interrupted = True
        if signum == signal.SIGHUP:
            devnull = os.open(os.devnull, os.O_WRONLY)
            for fd in self._on_terminal:
                with contextlib.suppress(OSError):
                    os.dup2(devnull, fd)
            os.close(devnull)

    def __enter__(self) -> StopSignals:
        for sig in STOP_SIGNALS:
            self._previous[sig] = signal.getsignal(sig)
            signal.signal(sig, self._on_signal)
        return self

    def __exit__(self, *_exc: type[BaseException] | BaseException | TracebackType | None) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


def environment(plan: RunPlan, log_dir: Path) -> dict[str, str]:
    """Every process's environment: the run's own domain, discovery on this machine, the summary folder."""
    env = dict(os.environ)
    env.update(
        ROS_DOMAIN_ID=str(plan.domain_id),
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        PYTHONUNBUFFERED="1",
        RCUTILS_COLORIZED_OUTPUT="0",
        **{SUMMARY_DIR_ENV: str(log_dir)},
    )
    # rcl's own log files go with the run (DIR/logs/ros) instead of piling up in ~/.ros/log
    env.setdefault("ROS_LOG_DIR", str(log_dir / "ros"))
    return env


class Run:
    """One run of the graph from its plan; :meth:`execute` returns run_graph's exit code."""

    def __init__(self, plan: RunPlan) -> None:
        self.plan = plan
        self.procs: list[Proc] = []
        self.recorder: Proc | None = None
        self.probes: list[tuple[subprocess.Popen[bytes], Path]] = []
        self.failure: str | None = None
        self.cleanups: list[ShmCleanup] = []
        self.started = time.monotonic()
        self.log_dir = self._make_log_dir()
        self.env = environment(plan, self.log_dir)
        self.injector = FaultInjector(plan.faults, self.procs, self.relaunch)
        self.placement: TwoHosts | None = None
        self.link_schedule: LinkSchedule | None = None
        #: what supervise noted (a far-side process that the run's end did not reach)
        self.ending_notices: list[str] = []
        self.link_removed: list[str] = []
        self.external: ExternalController | None = None
        if plan.external is not None:
            ignore = (*plan.nodes, RECORDER)
            self.external = ExternalController(plan.external, plan.params.sim.mode, ignore, self.log_dir, self.env)

    def _make_log_dir(self) -> Path:
        """DIR itself, or (recording: the recorder creates DIR) a temporary folder moved to DIR/logs at the end."""
        out = self.plan.out
        try:
            log_dir = Path(tempfile.mkdtemp(prefix="run_graph_", dir=out.parent)) if self.plan.record else out
            if not self.plan.record:
                out.mkdir()
        except OSError as exc:  # e.g. root under /proc, a read-only file system
            raise UsageError(f"--out {out}: cannot create a folder in {out.parent} ({exc.strerror})") from None
        (log_dir / "params.yaml").write_text(dump_params_yaml(self.plan.params), encoding="utf-8")
        return log_dir

    def start(
        self, name: str, command: list[str] | None = None, log_name: str | None = None, hosts: tuple[str, ...] = ()
    ) -> Proc:
        path = self.log_dir / f"{log_name or name}.log"
        own = command or self.plan.command(name, hosts)
        if self.placement is None:
            return launch(name, own, path, self.env, self.procs, hosts)
        placed = command or self.placement.command(name, own)  # a relaunch's is placed already
        return launch(name, placed, path, self.placement.env(name, self.env), self.procs, hosts)

    def relaunch(self, name: str, command: list[str], log_name: str) -> Proc:
        return self.start(name, command, log_name)

    def execute(self) -> int:
        self.say_start()
        self.cleanups.append(remove_zombie_segments())  # what earlier killed processes left in /dev/shm
        progress = Progress(self.plan.params.sim.duration, self.plan.quiet)
        with StopSignals() as interrupted:
            try:
                self.failure = self.launch_and_supervise(progress, interrupted)
            finally:
                progress.end()
                self.end_link_faults()
                self.stop_all()
                self.remove_link()
            if interrupted() and self.failure is None:
                self.failure = "interrupted"
        final_dir = self.move_logs()
        self.cleanups.append(remove_zombie_segments())  # this run's killed processes (every process has ended)
        return self.report(final_dir)

    def launch_and_supervise(self, progress: Progress, interrupted: StopSignals) -> str | None:
        try:
            if self.plan.two_hosts:
                self.open_link()
            return self.launch_graph(progress, interrupted)
        except LinkError as exc:
            return str(exc)

    def launch_graph(self, progress: Progress, interrupted: StopSignals) -> str | None:
        if self.plan.record:
            self.recorder = self.start(RECORDER)
            failure = wait_ready(self.recorder, self.log_dir, interrupted)
            if failure is not None:
                return failure
        if self.plan.stall_probe:
            start_stall_probes(self.log_dir, self.env, self.probes)
        started = self.started
        for name, hosts in self.plan.processes():
            if "plant_simulator" in hosts and self.external is not None:
                failure = self.await_external(interrupted)
                if failure is not None:
                    return failure
                started = time.monotonic()  # the run's --timeout counts from the controller's match
            self.start(name, hosts=hosts)
        graph = [p for p in self.procs if p is not self.recorder]
        observers = [self.recorder] if self.recorder is not None else []
        placement = self.placement
        rig = placement.side("plant_simulator") if placement is not None else None
        far_side = [p for p in graph if placement.side(p.name) != rig] if placement is not None else []
        return supervise(
            graph, self.log_dir, progress, started, self.plan.timeout_s, interrupted, self.injector, observers,
            far_side, self.ending_notices,
        )  # fmt: skip

    def open_link(self) -> None:
        """--two-hosts: the link (stale ones removed first) with its whole-run faults on, before any node starts."""
        self.placement = TwoHosts.open(self.plan.discovery, self.plan.domain_id)
        if not self.plan.quiet:
            names = self.placement.link.names
            print(f"[run_graph] two hosts: rig {names['rig']}, ecu {names['ecu']} (controller), UDP only, "
                  f"{self.plan.discovery} discovery", flush=True)  # fmt: skip
        self.link_schedule = LinkSchedule(self.plan.link_faults, self.placement.link)
        self.injector.timed.append(self.link_schedule.poll)
        self.link_schedule.begin()

    def end_link_faults(self) -> None:
        """Every link fault off and its counters read (the graph has finished or failed; the link still exists)."""
        if self.link_schedule is not None:
            try:
                self.link_schedule.finish(self.injector.origin)
            except (LinkError, ValueError) as exc:  # ValueError: counters that are not JSON
                self.failure = self.failure or str(exc)

    def remove_link(self) -> None:
        if self.placement is not None:
            try:
                self.link_removed = self.placement.close()
            except LinkError as exc:
                self.failure = self.failure or str(exc)

    def two_hosts_record(self, final_dir: Path, notices: list[str]) -> dict[str, Any] | None:
        """summary.json's ``two_hosts``; the link's notices (a partition that did not happen, a link that
        did not carry the streams) are appended to ``notices``."""
        if self.placement is None or self.link_schedule is None:
            return None
        entries = self.link_schedule.entries
        verdict = link_verdict(read_summary(final_dir, "plant_simulator"), self.plan.params, entries)
        notices += self.link_schedule.not_done()
        if verdict is not None and verdict["text"]:
            notices.append(verdict["text"])
        return {**self.placement.describe(), "link_faults": entries, "link_verdict": verdict,
                "namespaces_removed": self.link_removed}  # fmt: skip

    def await_external(self, interrupted: StopSignals) -> str | None:
        """Say the contract, start the watch, wait (at most --timeout) for the user's controller to match."""
        assert self.external is not None
        say_contract(self.plan.domain_id, self.plan.params_file)
        self.external.start()
        return self.external.wait(time.monotonic() + self.plan.timeout_s, interrupted, self.plan.quiet)

    def stop_all(self) -> None:
        """The graph, then the probes, then the recorder (which then closes its bag)."""
        stop([p for p in self.procs if p is not self.recorder], notices=self.ending_notices)
        stop_stall_probes(self.probes)
        if self.external is not None:
            self.external.stop()
        recorder = self.recorder
        if recorder is not None:
            stop([recorder], notices=self.ending_notices)
            if self.failure is None and recorder.succeeded() is False and not recorder.killed:
                self.failure = f"recorder {recorder.ended()}: {recorder.error_line()}"
        for p in self.procs:
            p.log.close()

    def move_logs(self) -> Path:
        """Recording: the temporary log folder becomes DIR/logs (DIR itself if the bag folder is missing)."""
        if not self.plan.record:
            return self.log_dir
        out = self.plan.out
        final_dir = out / "logs" if out.is_dir() else out
        final_dir.mkdir(parents=True, exist_ok=True)
        for item in self.log_dir.iterdir():
            shutil.move(str(item), final_dir / item.name)
        with contextlib.suppress(OSError):
            self.log_dir.rmdir()
        for p in self.procs:
            p.log_path = final_dir / p.log_path.name
        return final_dir

    def report(self, final_dir: Path) -> int:
        """``summary.json``, its warnings, every node's summary line, the exit code."""
        plan = self.plan
        shm = {
            "segments": sum(c.removed for c in self.cleanups),
            "freed_bytes": sum(c.freed_bytes for c in self.cleanups),
        }
        if shm["segments"] and not plan.quiet:
            print(
                f"[run_graph] removed {shm['segments']} shared-memory segments of dead processes from /dev/shm "
                f"({shm['freed_bytes'] / 1e6:.1f} MB)",
                flush=True,
            )
        notices = [*plan.warnings, *self.injector.not_done(), *self.ending_notices]
        two_hosts = self.two_hosts_record(final_dir, notices)
        record = RunRecord(
            params=plan.params,
            domain_id=plan.domain_id,
            record=plan.record,
            wall_s=time.monotonic() - self.started,
            failure=self.failure,
            faults=self.injector.done,
            shm_removed=shm,
            notices=notices,
            stall_probes=[final_dir / path.name for _, path in self.probes] if plan.stall_probe else None,
            two_hosts=two_hosts,
            external=self.external.record if self.external is not None else None,
        )
        summary = write_run_summary(final_dir, record, self.procs)
        self.failure = summary["run"]["error"]  # a bag that lost messages fails the run too
        for warning in summary["run"]["warnings"]:
            print(f"run_graph: warning: {warning}", file=sys.stderr, flush=True)
        if not plan.quiet:
            for name in (*NODES, RECORDER):
                node = summary["nodes"].get(name)
                if node is not None and "summary_line" in node:
                    print(f"[run_graph] {name}: {node['summary_line']}", flush=True)
            if summary["run"].get("cpu") is not None:
                print(f"[run_graph] {cpu_text(summary['run']['cpu'])}", flush=True)
            if summary.get("machine_stalls") is not None:
                print(f"[run_graph] {stall_text(summary['machine_stalls'])}", flush=True)
        if self.failure is not None:
            print(f"run_graph: error: {self.failure}", file=sys.stderr, flush=True)
            return 130 if self.failure == "interrupted" else 1
        if not plan.quiet:
            print(f"[run_graph] done in {time.monotonic() - self.started:.1f} s; results in {plan.out}", flush=True)
        return 0

    def say_start(self) -> None:
        plan, p = self.plan, self.plan.params
        if not plan.quiet:
            controller = self.external.label if self.external is not None else p.controller.algorithm
            print(
                f"[run_graph] {p.sim.mode}, controller {controller}, {p.sim.duration:g} s at "
                f"{p.sim.rate_hz:g} Hz, ROS_DOMAIN_ID={plan.domain_id}, record {'on' if plan.record else 'off'}, "
                f"out {plan.out}",
                flush=True,
            )
        for warning in plan.warnings:
            print(f"run_graph: warning: {warning}", file=sys.stderr, flush=True)
