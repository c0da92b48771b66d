"""Watching a running graph: the recorder's readiness, the plant's progress, a node's failure, the end.

Everything comes from what the nodes write for their supervisor (:mod:`halfcar_ros.nodes.reports`):
the plant's ``started`` and ``progress`` events, the recorder's ``recording`` event, and the
processes' exits.  No log text is parsed.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from halfcar_ros.graph.busy import EXTENSION_S, BusyWatch, waited_text
from halfcar_ros.graph.faults import FaultInjector
from halfcar_ros.graph.processes import Proc
from halfcar_ros.nodes.names import PLANT
from halfcar_ros.nodes.reports import PROGRESS, RECORDING, STARTED, EventReader, events_path, read_summary

RECORDER_READY_TIMEOUT_S = 30.0
#: After the plant has finished, how long the other nodes get to finish by themselves [s]; one still
#: working then (:mod:`~halfcar_ros.graph.busy`) gets up to ``busy.EXTENSION_S`` more.
FINISH_GRACE_S = 15.0
#: How often the supervisor looks [s].
POLL_S = 0.05
#: A node failing while the plant, having reported an error of its own (in its summary, written before its
#: writers go), is still ending: the plant's exit is waited for this long at most, and the plant's error named,
#: not what it did to the others (a power monitor without the states).  Covers the plant's teardown watchdog
#: and its faulthandler backstop (:mod:`~halfcar_ros.nodes.teardown`) [s].
PLANT_EXIT_WAIT_S = 12.0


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


def wait_ready(recorder: Proc, folder: Path, interrupted: Callable[[], bool]) -> str | None:
    """Wait until the recorder says it records (its ``recording`` event); an error text if it fails or times out."""
    events = EventReader(events_path(folder, recorder.name))
    deadline = time.monotonic() + RECORDER_READY_TIMEOUT_S
    while time.monotonic() < deadline:
        if any(e.get("event") == RECORDING for e in events.new_events()):
            return None
        if recorder.poll() is not None:
            return f"recorder {recorder.ended()} before recording: {recorder.error_line()}"
        if interrupted():
            return "interrupted"
        time.sleep(POLL_S)
    return f"recorder did not report 'recording' within {RECORDER_READY_TIMEOUT_S:g} s"


class FirstFailure:
    """The failure a run is named by: the first process that failed, the plant first; a node that fails
    while the plant, having reported an error, is still ending is put off until the plant has exited (at
    most :data:`PLANT_EXIT_WAIT_S`), so that the run is named by the cause."""

    def __init__(self, plant: Proc, folder: Path) -> None:
        self.plant = plant
        self.folder = folder
        self.deferred_at: float | None = None

    def first(self, procs: Sequence[Proc]) -> str | None:
        """The failure text (``NAME exited with code N: error line``), or None while none is to be named."""
        others = (p for p in procs if p is not self.plant)
        failed = [p for p in (self.plant, *others) if p.succeeded() is False and not p.killed]
        if not failed:
            return None
        if failed[0] is not self.plant and self.plant.poll() is None and self.plant_reported_error():
            self.deferred_at = self.deferred_at or time.monotonic()
            if time.monotonic() - self.deferred_at < PLANT_EXIT_WAIT_S:
                return None
        return f"{failed[0].name} {failed[0].ended()}: {failed[0].error_line()}"

    def plant_reported_error(self) -> bool:
        summary = read_summary(self.folder, PLANT)
        return summary is not None and summary.get("exit_code") not in (None, 0)


def supervise(
    graph: list[Proc],
    folder: Path,
    progress: Progress,
    started: float,
    timeout_s: float,
    interrupted: Callable[[], bool],
    injector: FaultInjector | None = None,
    observers: Sequence[Proc] = (),
    far_side: Sequence[Proc] = (),
    notices: list[str] | None = None,
    finish_grace_s: float = FINISH_GRACE_S,
) -> str | None:
    """Watch the graph until it has finished; the failure text, or None for a complete run.

    ``observers`` (the recorder) are not waited for, but one that fails fails the run.
    ``far_side``: the processes across a two-host link from the plant (the ECU's controller).  Over a
    link that does not carry the streams, not even the end of the run may reach them (no state, no
    sign of the plant's leaving); still running ``finish_grace_s`` after the plant finished, they are
    left for run_graph to stop, with a line in ``notices``, instead of failing the run.  A process still
    working when the grace ends (:class:`~halfcar_ros.graph.busy.BusyWatch`) is waited for, up to
    ``busy.EXTENSION_S`` longer, with a line in ``notices`` (:func:`~halfcar_ros.graph.busy.waited_text`).
    """
    plant = next(p for p in graph if PLANT in p.hosts)
    plant_events = EventReader(events_path(folder, PLANT))
    plant_failure = FirstFailure(plant, folder)
    plant_done_at: float | None = None
    busy = BusyWatch()
    extended: set[str] = set()
    while True:
        if interrupted():
            return "interrupted"
        for event in plant_events.new_events():
            if event.get("event") == STARTED and injector is not None:
                injector.plant_started()
            elif event.get("event") == PROGRESS and isinstance(event.get("t"), (int, float)):
                progress.update(float(event["t"]))
        if injector is not None:
            injector.poll(graph)
        failure = plant_failure.first((*graph, *observers))
        if failure is not None:
            return failure
        if plant.succeeded() and plant_done_at is None:
            plant_done_at = time.monotonic()
        if all(p.poll() is not None for p in graph):
            if extended and notices is not None and plant_done_at is not None:
                notices.append(
                    waited_text(
                        sorted(extended), time.monotonic() - plant_done_at, "the plant finished", finish_grace_s
                    )
                )
            return None
        if plant_done_at is not None:
            waiting = [p for p in graph if p.poll() is None]
            busy.sample([p.popen.pid for p in waiting])
            late = time.monotonic() - plant_done_at - finish_grace_s
            working = [p.name for p in waiting if busy.busy(p.popen.pid)] if late > 0 else []
            if working and late <= EXTENSION_S:
                if not set(working) <= extended and not progress.quiet:
                    print(
                        f"[run_graph] {', '.join(working)} still working {finish_grace_s:g} s after the plant "
                        f"finished; waiting for it (at most {EXTENSION_S:g} s more)",
                        flush=True,
                    )
                extended.update(working)
            elif late > 0:
                names = ", ".join(p.name for p in waiting)
                if all(p in far_side for p in waiting):
                    if notices is not None:
                        notices.append(
                            f"{names}, across the link, had not stopped {finish_grace_s:g} s after the plant "
                            "finished: the run's end did not reach it over the link; run_graph stopped it (SIGINT)"
                        )
                    return None
                longer = f" ({late + finish_grace_s:.0f} s, still working after {finish_grace_s:g})" if extended else ""
                return f"the plant finished but {names} did not stop within {finish_grace_s:g} s{longer}"
        if time.monotonic() - started > timeout_s:
            return f"the run did not finish within {timeout_s:g} s (--timeout)"
        time.sleep(POLL_S)
