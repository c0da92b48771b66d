"""``run_graph --controller external[:NAME]``: the graph without its controller, waiting for the user's own.

run_graph starts everything but the controller, prints :data:`CONTRACT_SUMMARY` and the domain,
and starts :mod:`halfcar_ros.graph.controller_watch` in the run's domain.  The plant is started once
the watch reports a node whose ``/halfcar/command`` publisher and ``/halfcar/state`` subscriber
match the plant's (NAME, if given, being the publisher), at most ``--timeout`` seconds after the
start; until then run_graph says every :data:`WAITING_REPORT_S` what it still misses.  At the end
the watch's record (every node seen on ``/halfcar/command``: name, namespace, whether it announced
parameters) goes into ``summary.json`` as ``run.external_controller``.  The contract itself is
doc/external-controller.md.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import IO, Any

from halfcar_ros.core.params import ALGORITHMS
from halfcar_ros.graph import controller_watch
from halfcar_ros.graph.processes import stop_with_parent
from halfcar_ros.nodes.reports import EventReader, events_path, read_summary

EXTERNAL = "external"
#: While waiting, run_graph repeats what is missing every this many seconds.
WAITING_REPORT_S = 5.0
#: How long the watch gets to write its record after SIGINT [s].
WATCH_STOP_GRACE_S = 10.0

#: The contract in one paragraph (run_graph prints it; doc/external-controller.md has it verbatim).
CONTRACT_SUMMARY = (
    "External controller: run_graph runs the road, the plant, the power monitor and the recorder, and no "
    "controller. Yours subscribes /halfcar/state and publishes /halfcar/command, both std_msgs/msg/Float64MultiArray "
    "with the layout label of doc/topics.md; a command is t, k, u_f, u_r [N] (positive pushes the body up), t and k "
    "copied from the state it answers. QoS: RELIABLE both ways, and the command publisher TRANSIENT_LOCAL (the "
    "recorder's reader asks for it, and the lockstep plant's: a VOLATILE or BEST_EFFORT publisher is never recorded; "
    "check with ros2 topic info -v /halfcar/command). Lockstep: answer every state k < N with command k, in order, "
    "and nothing for k = N; the "
    "plant waits sim.lockstep_timeout for each. Realtime: answer the newest state; the plant holds the last command "
    "and applies u = 0 while it is older than sim.command_timeout. Optional: /halfcar/controller_state rows and "
    "one announcement on /halfcar/parameters naming your controller. Contract and example: "
    "doc/external-controller.md, examples/skyhook_controller.py."
)


def controller_option(text: str) -> str:
    """``--controller``'s value: a built-in law, ``external`` or ``external:NAME`` (argparse type)."""
    law, name = split_controller(text)
    if law is None and name is None:
        raise argparse.ArgumentTypeError(
            f"invalid choice: '{text}' (choose from {', '.join(ALGORITHMS)}, {EXTERNAL}, {EXTERNAL}:NODE_NAME)"
        )
    return text


def split_controller(text: str) -> tuple[str | None, str | None]:
    """``(law, None)`` for a built-in law, ``(None, NAME)`` for ``external:NAME`` (``""``: any node), else both None."""
    if text in ALGORITHMS:
        return text, None
    head, colon, name = text.partition(":")
    if head == EXTERNAL and (not colon or (name and "/" not in name and " " not in name)):
        return None, name
    return None, None


def say_contract(domain_id: int, params_file: Path) -> None:
    """The contract's summary and how to join the run's domain (stdout, also with --quiet)."""
    print(f"[run_graph] {CONTRACT_SUMMARY}", flush=True)
    print(
        f"[run_graph] the run's domain: ROS_DOMAIN_ID={domain_id} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST; e.g. "
        f"ROS_DOMAIN_ID={domain_id} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST python3 examples/skyhook_controller.py "
        f"--ros-args --params-file {params_file}",
        flush=True,
    )


class ExternalController:
    """The watch process of one run: start it, wait for the match, stop it and keep its record."""

    def __init__(self, name: str, mode: str, ignore: Sequence[str], log_dir: Path, env: Mapping[str, str]) -> None:
        self.name = name
        self.mode = mode
        self.ignore = list(ignore)
        self.log_dir = log_dir
        self.env = dict(env)
        self.popen: subprocess.Popen[bytes] | None = None
        self.log: IO[bytes] | None = None
        self.record: dict[str, Any] | None = None

    @property
    def label(self) -> str:
        return f"{EXTERNAL}:{self.name}" if self.name else EXTERNAL

    def start(self) -> None:
        self.log = (self.log_dir / f"{controller_watch.NAME}.log").open("wb")
        command = [sys.executable, "-m", "halfcar_ros.graph.controller_watch", "--mode", self.mode,
                   "--name", self.name, "--ignore", ",".join(self.ignore)]  # fmt: skip
        self.popen = subprocess.Popen(
            command, stdout=self.log, stderr=subprocess.STDOUT, env=self.env, start_new_session=True,
            preexec_fn=stop_with_parent,
        )  # fmt: skip

    def wait(self, deadline: float, interrupted: Callable[[], bool], quiet: bool) -> str | None:
        """Until the watch reports a match (None) or ``deadline`` (monotonic) passes: the failure text."""
        events = EventReader(events_path(self.log_dir, controller_watch.NAME))
        status = "nothing seen yet"
        said = 0.0
        started = time.monotonic()
        while True:
            for event in events.new_events():
                if event.get("event") == controller_watch.MATCHED:
                    nodes = ", ".join(f"{n.get('namespace', '/').rstrip('/')}/{n.get('node')}" for n in event["nodes"])
                    if not quiet:
                        print(f"[run_graph] external controller matched: {nodes}; starting the plant", flush=True)
                    return None
                if event.get("event") == controller_watch.WAITING:
                    status = str(event.get("status"))
            now = time.monotonic()
            if interrupted():
                return "interrupted"
            if self.popen is not None and self.popen.poll() is not None:
                return f"the controller watch exited with code {self.popen.poll()} (see {controller_watch.NAME}.log)"
            if now >= deadline:
                return (
                    f"no external controller matched /halfcar/state and /halfcar/command within "
                    f"{deadline - started:.0f} s (--timeout): {status}"
                )
            if not quiet and now - said >= WAITING_REPORT_S:
                said = now
                waited = now - started
                print(f"[run_graph] waiting for the {self.label} controller ({waited:.0f} s): {status}", flush=True)
            time.sleep(0.05)

    def stop(self) -> None:
        """SIGINT the watch, wait for it, keep its record (``summary.json``'s ``run.external_controller``)."""
        popen = self.popen
        if popen is not None and popen.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                popen.send_signal(signal.SIGINT)
            try:
                popen.wait(timeout=WATCH_STOP_GRACE_S)
            except subprocess.TimeoutExpired:
                popen.kill()
                popen.wait()
        if self.log is not None:
            self.log.close()
        found = read_summary(self.log_dir, controller_watch.NAME) or {}
        self.record = {
            "label": self.label,
            "expected_name": self.name or None,
            "matched_after_s": found.get("matched_after_s"),
            "nodes": found.get("command_publishers", []),
        }
