"""A realtime run's passive-fallback windows, from its bag: a note of the run and a figure.

State k carries the flag of the step that ended at t_k (``passive_fallback``), so a window of
flagged states k0..k1 is the time [t_k0 - h, t_k1] the plant ran passive: the same windows the
plant's summary lists (``fallback_windows``), here measured in the recording itself.  The figure
shows the command age against ``sim.command_timeout`` with the windows shaded (e.g. a link
partition of a two-host run, a controller that was killed).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import numpy.typing as npt

from halfcar_ros.analysis.runs import Run
from halfcar_ros.topics import STATE

#: Windows a note lists by name (the longest ones, in time order).
NOTE_WINDOWS = 5


def fallback_windows(
    t: npt.NDArray[np.float64], flag: npt.NDArray[np.float64], h: float
) -> list[tuple[float, float, int]]:
    """``(start, end, steps)`` of each run of flagged states, in time order."""
    on = np.asarray(flag) != 0.0
    if not on.any():
        return []
    edges = np.diff(np.concatenate(([0], on.astype(np.int8), [0])))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    return [(float(t[a]) - h, float(t[b]), int(b - a + 1)) for a, b in zip(starts, ends, strict=True)]


def _windows_of(run: Run) -> list[tuple[float, float, int]]:
    state = run.topics.get(STATE.name, {})
    if run.params.sim.mode != "realtime" or "passive_fallback" not in state or "t" not in state:
        return []
    return fallback_windows(np.asarray(state["t"]), np.asarray(state["passive_fallback"]), run.params.sim.dt)


def fallback_note(run: Run) -> str | None:
    """One note listing a realtime run's fallback windows (the longest :data:`NOTE_WINDOWS`); None without any."""
    windows = _windows_of(run)
    if not windows:
        return None
    shown = sorted(sorted(windows, key=lambda w: w[1] - w[0], reverse=True)[:NOTE_WINDOWS])
    text = ", ".join(f"{a:.3f}-{b:.3f} s ({n} steps)" for a, b, n in shown)
    more = f" and {len(windows) - len(shown)} shorter" if len(windows) > len(shown) else ""
    total = sum(n for _, _, n in windows)
    return (
        f"passive fallback windows in the bag (command older than sim.command_timeout = "
        f"{run.params.sim.command_timeout * 1e3:g} ms): {text}{more}; {total} steps in {len(windows)} "
        f"window{'s' if len(windows) != 1 else ''}"
    )


def write_fallback_figures(runs: Sequence[Run], out_dir: Path, prefix: str = "") -> list[Path]:
    """``<prefix>fallback_<run>.png`` for each realtime run with a fallback window: command age over
    time (log scale) with the timeout and the windows shaded."""
    written: list[Path] = []
    for run in runs:
        windows = _windows_of(run)
        if not windows:
            continue
        import matplotlib.pyplot as plt

        state = run.topics[STATE.name]
        t, age = np.asarray(state["t"]), np.asarray(state["command_age"])
        fig, ax = plt.subplots(figsize=(9, 3.2))
        for a, b, _ in windows:
            ax.axvspan(a, b, color="#d62728", alpha=0.25, lw=0)
        ax.semilogy(t, np.maximum(age, run.params.sim.dt / 10) * 1e3, lw=0.8, color="#1f77b4", label="command age")
        ax.axhline(run.params.sim.command_timeout * 1e3, color="k", ls="--", lw=0.8, label="sim.command_timeout")
        ax.plot([], [], color="#d62728", alpha=0.4, lw=6, label="passive fallback")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("command age [ms]")
        ax.set_title(f"{run.name}: passive fallback windows ({sum(n for *_, n in windows)} steps)", fontsize=10)
        ax.legend(loc="upper right", fontsize=8)
        fig.tight_layout()
        path = out_dir / f"{prefix}fallback_{re.sub(r'[^A-Za-z0-9_.-]', '_', run.name)}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written
