"""Whether the link carried a realtime two-host run's streams, from the plant's own figures.

A link too slow or too lossy for the state and command streams does not stop a realtime run: the
commands arrive late, the plant runs passive while they are older than ``sim.command_timeout``,
and the run completes.  So the run says it instead (one warning line and summary.json's
``two_hosts.link_verdict``) when more than :data:`FALLBACK_SHARE_LIMIT` of the steps ran passive,
leaving out the fallback that something else explains: a planned partition (windows that begin
before its end plus :data:`PARTITION_RECOVERY_S`) and the plant's own lateness (a window that
begins during one of its deadline-miss episodes or within ``sim.command_timeout`` and a step after
it, up to :data:`LATE_RECOVERY_S` past that: a stalled rig catches up on its late ticks with the
command it had, and then the next command is fresh; what lasts longer is the link's).  The plant falls back
exactly while the command is older than the timeout, so the share is the share of steps whose
command came too late.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from halfcar_ros.core.params import Params

#: The share of steps (outside a partition's windows) that may run passive on a link that carries the streams.
FALLBACK_SHARE_LIMIT = 0.01
#: A fallback window beginning up to this long after a partition's end is the partition's [s].
PARTITION_RECOVERY_S = 1.0
#: A fallback window that begins in a late span of the plant is the plant's up to this long past the span [s].
LATE_RECOVERY_S = 0.02


def excused_steps(
    windows: Sequence[Sequence[float]],
    partitions: Sequence[tuple[float, float]],
    late: Sequence[tuple[float, float]],
    h: float,
) -> int:
    """Steps of the fallback windows ``[start, end]`` (simulated time) that overlap a partition's
    ``(T0, T1 + PARTITION_RECOVERY_S)`` (all of them), or that begin inside one of the ``late``
    spans of the plant (up to :data:`LATE_RECOVERY_S` past the span's end); in realtime,
    simulated time = seconds since the plant started."""
    steps = 0
    for start, end in windows:
        if any(start < t1 + PARTITION_RECOVERY_S and end > t0 for t0, t1 in partitions):
            steps += round((end - start) / h)
            continue
        spans = [b for a, b in late if a <= start <= b]
        if spans:
            steps += round((min(end, max(spans) + LATE_RECOVERY_S) - start) / h)
    return steps


def late_spans(plant: Mapping[str, Any], params: Params) -> list[tuple[float, float]]:
    """The plant's deadline-miss episodes as simulated-time spans, each extended by the command
    timeout and a step (where the fallback they cause begins)."""
    h, timeout = params.sim.dt, params.sim.command_timeout
    spans = []
    for episode in plant.get("deadline_miss_windows") or []:
        if isinstance(episode, Mapping) and isinstance(episode.get("at_s"), (int, float)):
            at, misses = float(episode["at_s"]), int(episode.get("misses") or 1)
            spans.append((at, at + (misses + 1) * h + timeout))
    return spans


def link_verdict(
    plant: Mapping[str, Any] | None, params: Params, faults: Sequence[Mapping[str, Any]]
) -> dict[str, Any] | None:
    """The verdict of a realtime run from the plant's summary and the link's fault entries
    (:class:`~halfcar_ros.graph.link_schedule.LinkSchedule`); None for lockstep or without a plant summary."""
    if params.sim.mode != "realtime" or not plant or not plant.get("steps_done"):
        return None
    partitions = [
        (float(f["started_s"]), float(f["ended_s"]))
        for f in faults
        if f.get("fault") == "partition" and f.get("started_s") is not None
    ]
    windows = plant.get("fallback_windows") or []
    fallback = int(plant.get("fallback_steps") or 0)
    excused = excused_steps(windows, partitions, late_spans(plant, params), params.sim.dt)
    share = max(fallback - excused, 0) / int(plant["steps_done"])
    verdict: dict[str, Any] = {
        "carried": share <= FALLBACK_SHARE_LIMIT,
        # passive steps that neither a partition nor the plant's own deadline misses explain
        "link_fallback_share": share,
        "fallback_share_limit": FALLBACK_SHARE_LIMIT,
        "fallback_steps": fallback,
        "command_age_p50_ms": plant.get("command_age_p50_ms"),
        "command_age_p99_ms": plant.get("command_age_p99_ms"),
        "command_timeout_ms": params.sim.command_timeout * 1e3,
        # with more episodes than the summary lists windows, the share is an upper bound
        "windows_complete": int(plant.get("fallback_episodes") or 0) <= len(windows),
        "text": None,
    }
    if not verdict["carried"]:
        verdict["text"] = verdict_text(verdict, faults)
    return verdict


def verdict_text(verdict: Mapping[str, Any], faults: Sequence[Mapping[str, Any]]) -> str:
    """The one line of a link that did not carry the streams."""
    link = "; ".join(
        f"--link-rate {f['rate']}: tbf dropped {f['dropped_packets']} packets"
        if f["fault"] == "rate"
        else f"--link-loss {f['pct']:g}: {f['dropped_packets']} packets dropped"
        for f in faults
        if f.get("fault") in ("rate", "loss")
    )
    where = "the partition and " if any(f.get("fault") == "partition" for f in faults) else ""
    share, timeout = 100 * verdict["link_fallback_share"], verdict["command_timeout_ms"]
    return (
        f"the link did not carry the state and command streams: {share:.1f} % of the steps ran passive outside "
        f"{where}the plant's own deadline misses (command older than sim.command_timeout = {timeout:g} ms; "
        f"allowed {100 * FALLBACK_SHARE_LIMIT:g} %), "
        f"command age p50 {_ms(verdict['command_age_p50_ms'])}, "
        f"p99 {_ms(verdict['command_age_p99_ms'])}" + (f" ({link})" if link else "")
    )


def _ms(value: object) -> str:
    return f"{value:.1f} ms" if isinstance(value, (int, float)) else "n/a"
