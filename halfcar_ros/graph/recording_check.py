"""Whether a run's bag holds every message its nodes published: per topic, published against recorded.

Every node's summary says how many messages it published on each topic (``published``), the
recorder's how many it wrote (``messages_by_topic``) and which steps of the every-step topics
were missing as it wrote them (``step_gaps``: states, road and power rows are k = 0..N).  A topic
whose publisher was killed (an injected fault) has no count to compare; it is listed as such.
In a two-host run the messages of the nodes on the other host reach the recorder over the link:
what is missing of theirs is counted apart (``over_link``), the link's loss rather than the
recorder's, and the bag is incomplete all the same.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from halfcar_ros.nodes.names import RECORDER
from halfcar_ros.topics import CLOCK_TOPIC, LAYOUTS, PARAMETERS_TOPIC

#: The topics checked: the graph's rows, /clock and the parameter announcements.
CHECKED: tuple[str, ...] = (*LAYOUTS, CLOCK_TOPIC, PARAMETERS_TOPIC)


def _count(value: object) -> int | None:
    return value if isinstance(value, int) and not isinstance(value, bool) and value >= 0 else None


def recording_check(nodes: Mapping[str, Any], remote: frozenset[str] = frozenset()) -> dict[str, Any] | None:
    """``{topic: {published, recorded, missing, gaps[, out_of_order]}}`` and a verdict (None: no recorder summary).

    ``nodes`` is summary.json's ``nodes``: ``<node>`` for the instance that ran to the end,
    ``<node>.killed<i>`` for one killed by an injected fault (which wrote no summary).  ``remote``:
    the nodes on the other host of a two-host run; up to what they published of a topic, its missing
    messages are the link's (``over_link``; ``missing_over_link`` in all).
    """
    recorder = nodes.get(RECORDER)
    if not isinstance(recorder, dict) or not isinstance(recorder.get("messages_by_topic"), dict):
        return None
    recorded: dict[str, Any] = recorder["messages_by_topic"]
    found = recorder.get("step_gaps")
    gaps: dict[str, Any] = found if isinstance(found, dict) else {}
    published: dict[str, int] = {}
    from_remote: dict[str, int] = {}
    unknown: set[str] = set()
    for name, node in nodes.items():
        if name == RECORDER or name.startswith(f"{RECORDER}.") or not isinstance(node, dict):
            continue
        counts = node.get("published")
        if node.get("killed") or not isinstance(counts, dict):
            unknown.add(name.split(".")[0])  # its messages up to the kill are in the bag, uncounted
            continue
        for topic, n in counts.items():
            if topic in CHECKED and _count(n) is not None:
                published[topic] = published.get(topic, 0) + int(n)
                if name.split(".")[0] in remote:
                    from_remote[topic] = from_remote.get(topic, 0) + int(n)
    topics: dict[str, Any] = {}
    missing_total = over_link_total = out_of_order_total = 0
    for topic in CHECKED:
        if topic not in published and topic not in gaps:
            continue
        got = _count(recorded.get(topic, 0)) or 0
        entry: dict[str, Any] = {"published": published.get(topic), "recorded": got}
        found_gaps = gaps.get(topic)
        topic_gaps: dict[str, Any] = found_gaps if isinstance(found_gaps, dict) else {}
        publishers_known = not (unknown & _publishers(topic))
        gap_count = _count(topic_gaps.get("missing")) or 0
        if publishers_known:
            missing: int | None = max(published.get(topic, 0) - got, gap_count, 0)
        else:
            missing = gap_count or None  # the steps missing are still known for the every-step topics
        entry["missing"] = missing
        entry["gaps"] = topic_gaps.get("gaps", []) if isinstance(topic_gaps.get("gaps"), list) else []
        if not publishers_known:
            entry["note"] = "a publisher was killed (injected fault): its count is unknown"
        repeated = _count(topic_gaps.get("out_of_order")) or 0
        if repeated:  # a step recorded again, or after a later one: the bag is not the stream as published
            entry["out_of_order"] = repeated
            out_of_order_total += repeated
        if missing and from_remote.get(topic):
            entry["over_link"] = min(missing, from_remote[topic])
            over_link_total += entry["over_link"]
        topics[topic] = entry
        missing_total += missing or 0
    return {
        "topics": topics,
        "missing": missing_total,
        "missing_over_link": over_link_total,
        "complete": missing_total == 0,
        "out_of_order": out_of_order_total,
    }


def _publishers(topic: str) -> set[str]:
    """The graph's nodes that publish ``topic``."""
    return {
        "/halfcar/state": {"plant_simulator"},
        CLOCK_TOPIC: {"plant_simulator"},
        "/halfcar/road": {"road_profile"},
        "/halfcar/command": {"controller"},
        "/halfcar/controller_state": {"controller"},
        "/halfcar/power": {"power_monitor"},
        PARAMETERS_TOPIC: {"plant_simulator", "road_profile", "controller", "power_monitor"},
    }.get(topic, set())


def loss_text(check: Mapping[str, Any], over_link: bool = False) -> str:
    """One line: which topics lost how many messages, and which steps (when); ``over_link``: the link's share."""
    parts = []
    for topic, entry in check["topics"].items():
        missing = entry.get("over_link" if over_link else "missing")
        if not missing:
            continue
        text = f"{topic} {missing}" + (f" of {entry['published']}" if entry.get("published") is not None else "")
        gaps = entry.get("gaps") or []
        if gaps:
            shown = ", ".join(_gap_text(g) for g in gaps[:3]) + (", ..." if len(gaps) > 3 else "")
            text += f" (steps {shown})"
        parts.append(text)
    if over_link:
        return "over the link, the bag lacks messages the other host published: " + "; ".join(parts)
    return "the bag lost messages the nodes published: " + "; ".join(parts)


def order_text(check: Mapping[str, Any]) -> str:
    """One line: the every-step topics with messages recorded twice or after a later step, and how many."""
    topics = check["topics"].items()
    parts = [f"{topic} {entry['out_of_order']}" for topic, entry in topics if entry.get("out_of_order")]
    what = "the bag holds messages recorded twice or after a later step (the recorder's step check)"
    return f"{what}: " + "; ".join(parts)


def _gap_text(gap: Mapping[str, Any]) -> str:
    first, last, t = gap.get("first"), gap.get("last"), gap.get("t_after")
    steps = f"{first}" if first == last else f"{first}-{last}"
    return steps + (f" before t = {t:.3f} s" if isinstance(t, float) else "")
