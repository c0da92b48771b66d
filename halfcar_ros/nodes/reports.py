"""What a node reports to whoever supervises it: its status events and its summary.

Every event a node publishes on ``/halfcar/status`` (``{"node", "event", ...}``, JSON) is also
appended, one JSON object per line, to ``<dir>/<node>.events.jsonl``, and its shutdown summary is
written to ``<dir>/<node>.summary.json``, where ``<dir>`` is ``$HALFCAR_SUMMARY_DIR`` (``run_graph``
sets it).  ``run_graph`` follows a run through these files, never through log text.  No rclpy here.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

SUMMARY_DIR_ENV = "HALFCAR_SUMMARY_DIR"

#: Event kinds (the ``event`` field).
STARTED = "started"  # the plant's first step is next (``waited_s``); the recorder: it records (``topics``)
PROGRESS = "progress"  # the plant, every second of simulated time (``t``)
REJECTED = "rejected"
FALLBACK_START = "fallback_start"
FALLBACK_END = "fallback_end"
ERROR = "error"
#: the node hears nothing from a peer that is there and starts a new participant (``reason``; nodes.peer_probe)
REJOINING = "rejoining"
RECORDING = "recording"  # the recorder has created its bag and subscribed
#: a live parameter change took effect (``name``, ``old``, ``new``, and ``t``, ``k`` of the first
#: command computed with it); the recorder records it with the run
PARAMETER_CHANGED = "parameter_changed"


def unacknowledged_text(topics: Sequence[str], waited_s: float) -> str:
    """The warning of a node whose last messages on ``topics`` some reader had not acknowledged when it
    stopped waiting, ``waited_s`` after its end (its summary's ``unacknowledged``): that reader may never
    get them."""
    return (
        f"{', '.join(topics)}: not every reader had acknowledged the last messages {waited_s:.3g} s after the "
        "end; a reader may never get them (doc/faults.md#lost-messages)"
    )


def summary_dir() -> Path | None:
    """``$HALFCAR_SUMMARY_DIR``, or None where it is not set."""
    folder = os.environ.get(SUMMARY_DIR_ENV)
    return Path(folder) if folder else None


def summary_path(folder: Path, node: str) -> Path:
    return folder / f"{node}.summary.json"


def events_path(folder: Path, node: str) -> Path:
    return folder / f"{node}.events.jsonl"


def event_text(node: str, event: str, fields: Mapping[str, Any]) -> str:
    """The JSON of one event, as published and as written to the events file."""
    return json.dumps({"node": node, "event": event, **fields}, default=_json_default)


class EventLog:
    """Appends a node's events to its events file (nothing when ``$HALFCAR_SUMMARY_DIR`` is unset)."""

    def __init__(self, node: str) -> None:
        folder = summary_dir()
        self.path = events_path(folder, node) if folder is not None else None

    def write(self, text: str) -> None:
        if self.path is None:
            return
        with contextlib.suppress(OSError), self.path.open("a", encoding="utf-8") as f:
            f.write(text + "\n")


class EventReader:
    """Reads the events a node has appended to its file since the last call (a supervisor's tail)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.offset = 0

    def new_events(self) -> list[dict[str, Any]]:
        try:
            with self.path.open("rb") as f:
                f.seek(self.offset)
                data = f.read()
        except OSError:
            return []
        end = data.rfind(b"\n") + 1  # a line being written is read next time
        self.offset += end
        events = []
        for line in data[:end].splitlines():
            with contextlib.suppress(ValueError):
                event = json.loads(line)
                if isinstance(event, dict):
                    events.append(event)
        return events


def write_summary(summary: Mapping[str, Any]) -> None:
    """Write ``<$HALFCAR_SUMMARY_DIR>/<node>.summary.json`` if that environment variable is set."""
    folder = summary_dir()
    if folder is None:
        return
    with contextlib.suppress(OSError):
        summary_path(folder, str(summary["node"])).write_text(
            json.dumps(summary, indent=1, default=_json_default) + "\n", encoding="utf-8"
        )


def read_summary(folder: Path, node: str) -> dict[str, Any] | None:
    """A node's summary file, or None if it is missing or not a JSON object."""
    try:
        summary = json.loads(summary_path(folder, node).read_text("utf-8"))
    except (OSError, ValueError):
        return None
    return summary if isinstance(summary, dict) else None


def _json_default(value: object) -> object:
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return str(value)
