"""The QoS a played topic is offered with: its recorded publishers' profiles, merged as rosbag2's player does.

Several recorded profiles become one offer: best effort unless all were reliable, volatile unless
all were transient local.  Where the recording has no usable history (``unknown`` /
``system_default`` or depth 0, as Fast DDS reports remote publishers) the publisher keeps the last
:data:`FALLBACK_DEPTH` messages.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy

from halfcar_ros.bag.metadata import QosProfile
from halfcar_ros.nodes.local_params import PLAYER_FALLBACK_DEPTH as FALLBACK_DEPTH

_INFINITE_NS = 9223372036854775807


def merge_profiles(profiles: Sequence[QosProfile]) -> QosProfile | None:
    """One offer from several recorded ones (rosbag2's rule): reliable / transient local only if all were."""
    if not profiles:
        return None
    first = profiles[0]
    reliability = first.reliability
    durability = first.durability
    if any(p.reliability != reliability for p in profiles):
        reliability = "best_effort"
    if any(p.durability != durability for p in profiles):
        durability = "volatile"
    depth = max(p.depth for p in profiles)
    history = first.history if all(p.history == first.history for p in profiles) else "keep_last"
    return QosProfile(
        history=history,
        depth=depth,
        reliability=reliability,
        durability=durability,
        deadline=first.deadline,
        lifespan=first.lifespan,
        liveliness=first.liveliness,
        liveliness_lease_duration=first.liveliness_lease_duration,
        avoid_ros_namespace_conventions=first.avoid_ros_namespace_conventions,
    )


@dataclass(frozen=True)
class OfferedQos:
    """The rclpy ``QoSProfile`` a topic is played with, and how it was derived (for the start-up line)."""

    profile: Any
    text: str  # e.g. "reliable volatile keep_last 10"
    note: str  # "" or what was substituted ("no recorded history: keep_last 1000")
    raised_depth: bool = False  # the depth was raised to ``min_depth``


def _duration(d: Any) -> Any:
    """A recorded {sec, nsec} as an rclpy Duration; None for infinite or zero (rmw default: infinite)."""
    ns = int(d.sec) * 1_000_000_000 + int(d.nsec)
    if ns <= 0 or ns >= _INFINITE_NS or d.sec >= 9223372036:
        return None
    return Duration(nanoseconds=ns)


def to_rclpy_qos(
    recorded: QosProfile | None,
    reliability: str = "recorded",
    durability: str = "recorded",
    depth: int = 0,
    default: QosProfile | None = None,
    min_depth: int = 0,
) -> OfferedQos:
    """Map a stored profile (version-9 policy names) to an rclpy ``QoSProfile``, with the overrides.

    ``recorded`` None (the bag has no profile for the topic): ``default`` (rclpy's default
    publisher profile, or /clock's).  History ``unknown`` / ``system_default`` or depth 0 become
    KEEP_LAST :data:`FALLBACK_DEPTH`; ``best_available`` (a subscription-only request) becomes the
    stronger policy (reliable, transient local); ``unknown`` / ``system_default`` reliability and
    durability become reliable and volatile (rclpy's defaults).  ``min_depth`` raises a smaller
    KEEP_LAST depth (not an override of ``depth``) for a reliable offer: see :data:`MAX_SPEED_DEPTH`.
    """
    notes: list[str] = []
    p = recorded if recorded is not None else (default or QosProfile())
    if recorded is None:
        notes.append("no recorded QoS: rclpy default")
    rel_policy, dur_policy = _policies(
        p.reliability if reliability == "recorded" else reliability,
        p.durability if durability == "recorded" else durability,
        notes,
    )
    history, keep = _history(p, depth, notes)
    raised = depth == 0 and history == HistoryPolicy.KEEP_LAST and keep < min_depth
    raised = raised and rel_policy == ReliabilityPolicy.RELIABLE
    if raised:
        keep = min_depth
    kwargs: dict[str, Any] = {
        "history": history,
        "depth": keep,
        "reliability": rel_policy,
        "durability": dur_policy,
        "avoid_ros_namespace_conventions": p.avoid_ros_namespace_conventions,
        **_timing(p),
    }
    profile = QoSProfile(**kwargs)
    hist_text = "keep_all" if history == HistoryPolicy.KEEP_ALL else f"keep_last {keep}"
    text = f"{rel_policy.name.lower()} {dur_policy.name.lower()} {hist_text}"
    return OfferedQos(profile, text, "; ".join(notes), raised)


def _policies(rel: str, dur: str, notes: list[str]) -> tuple[ReliabilityPolicy, DurabilityPolicy]:
    """Reliability and durability for the stored names; a note for each name mapped to another policy."""
    rel_policy = {
        "reliable": ReliabilityPolicy.RELIABLE,
        "best_effort": ReliabilityPolicy.BEST_EFFORT,
        "best_available": ReliabilityPolicy.RELIABLE,
    }.get(rel, ReliabilityPolicy.RELIABLE)
    dur_policy = {
        "volatile": DurabilityPolicy.VOLATILE,
        "transient_local": DurabilityPolicy.TRANSIENT_LOCAL,
        "best_available": DurabilityPolicy.TRANSIENT_LOCAL,
    }.get(dur, DurabilityPolicy.VOLATILE)
    if rel not in ("reliable", "best_effort"):
        notes.append(f"recorded reliability {rel}: {rel_policy.name.lower()}")
    if dur not in ("volatile", "transient_local"):
        notes.append(f"recorded durability {dur}: {dur_policy.name.lower()}")
    return rel_policy, dur_policy


def _history(p: QosProfile, depth: int, notes: list[str]) -> tuple[HistoryPolicy, int]:
    """History and depth: the override ``depth``, else the stored ones, else keep last FALLBACK_DEPTH."""
    if depth > 0:
        return HistoryPolicy.KEEP_LAST, depth
    if p.history == "keep_all":
        return HistoryPolicy.KEEP_ALL, max(p.depth, 1)
    if p.history == "keep_last" and p.depth > 0:
        return HistoryPolicy.KEEP_LAST, p.depth
    notes.append(f"recorded history {p.history} depth {p.depth}: keep_last {FALLBACK_DEPTH}")
    return HistoryPolicy.KEEP_LAST, FALLBACK_DEPTH


def _timing(p: QosProfile) -> dict[str, Any]:
    """Deadline, lifespan and liveliness of the stored profile, where it has them."""
    out: dict[str, Any] = {}
    for name in ("deadline", "lifespan", "liveliness_lease_duration"):
        value = _duration(getattr(p, name))
        if value is not None:
            out[name] = value
    if p.liveliness == "manual_by_topic":
        out["liveliness"] = LivelinessPolicy.MANUAL_BY_TOPIC
    elif p.liveliness == "automatic":
        out["liveliness"] = LivelinessPolicy.AUTOMATIC
    return out
