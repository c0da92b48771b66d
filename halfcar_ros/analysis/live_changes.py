"""Live parameter changes of a recorded run: read from its ``/halfcar/status`` events, noted, marked in figures.

A realtime run's controller gains may change while it runs (``ros2 param set``,
:mod:`halfcar_ros.nodes.live_params`); each change is one ``parameter_changed`` event on
``/halfcar/status``, which the recorder records with the run.  Its ``t`` and ``k`` are those of the
first command computed with the new value.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from typing import Any, Protocol

from halfcar_ros.nodes.reports import PARAMETER_CHANGED


class _WithChanges(Protocol):
    parameter_changes: list[dict[str, Any]]


def parameter_changes(messages: Iterable[object]) -> list[dict[str, Any]]:
    """The ``parameter_changed`` events among a bag's ``/halfcar/status`` messages (JSON texts), in time order.

    An event without a name or a finite time is not a change (skipped)."""
    out: list[dict[str, Any]] = []
    for text in messages:
        try:
            event = json.loads(str(text))
        except ValueError:
            continue
        if not isinstance(event, dict) or event.get("event") != PARAMETER_CHANGED:
            continue
        t = event.get("t")
        if not isinstance(event.get("name"), str) or not isinstance(t, (int, float)) or not math.isfinite(t):
            continue
        out.append(event)
    return sorted(out, key=lambda e: float(e["t"]))


def change_note(change: dict[str, Any]) -> str:
    """One line of a run's notes for one change."""
    k = change.get("k")
    step = f", step {k}" if isinstance(k, (int, float)) else ""
    return (
        f"live parameter change at t = {float(change['t']):.3f} s{step}: {change['name']} "
        f"{change.get('old')!r} -> {change.get('new')!r} (ros2 param set on {change.get('node', '?')})"
    )


def mark_changes(ax: Any, runs: Sequence[_WithChanges], first_panel: bool) -> None:
    """A dash-dotted vertical line at each live change of ``runs`` (one legend entry, in the first panel)."""
    times = sorted({float(c["t"]) for run in runs for c in run.parameter_changes})
    for i, t in enumerate(times):
        label = "live parameter change" if first_panel and i == 0 else None
        ax.axvline(t, color="#e377c2", linestyle="-.", linewidth=1.2, label=label, zorder=1.7)
