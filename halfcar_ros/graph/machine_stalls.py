"""A realtime run's machine-stall probes: one per CPU while the graph runs; the plant's misses against their gaps.

The probe itself and the attribution arithmetic are :mod:`halfcar_ros.graph.stall_probe`.
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from halfcar_ros.graph import stall_probe
from halfcar_ros.graph.processes import stop_with_parent

#: How long stop_stall_probes waits for a probe to say it is ready before it stops it [s].
PROBE_READY_TIMEOUT_S = 5.0


def start_stall_probes(
    folder: Path, env: Mapping[str, str], probes: list[tuple[subprocess.Popen[bytes], Path]]
) -> None:
    """One :mod:`halfcar_ros.graph.stall_probe` per CPU of this process, each writing ``stall_probe.cpu<N>.json``
    (its output in ``stall_probe.cpu<N>.log``), appended to ``probes`` as they start."""
    for cpu in sorted(os.sched_getaffinity(0)):
        path = folder / f"stall_probe.cpu{cpu}.json"
        with path.with_suffix(".log").open("wb") as log:
            popen = subprocess.Popen(
                [sys.executable, "-m", "halfcar_ros.graph.stall_probe", "--cpu", str(cpu), "--out", str(path)],
                stdout=log,
                stderr=subprocess.STDOUT,
                env=dict(env),
                start_new_session=True,
                preexec_fn=stop_with_parent,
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
    if not (isinstance(ticks, (int, float)) and stall_probe.is_finite_number(ticks) and ticks > 0):
        out = stall_probe.attribute([], records)
        for key in ("episodes", "misses", "episodes_in_machine_stalls", "misses_in_machine_stalls"):
            out[key] = None
        out.update(misses_outside_machine_stalls=None, plant_summary=False)
        return out
    lo, hi = plant.get("loop_perf_from"), plant.get("loop_perf_to")
    loop: tuple[float, float] | None = None
    if isinstance(lo, (int, float)) and isinstance(hi, (int, float)):
        loop = (float(lo), float(hi)) if stall_probe.is_finite_number(lo) and stall_probe.is_finite_number(hi) else None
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
