"""When an observer may subscribe a graph topic: after the graph's own readers of it.

A DDS writer hands each sample to its matched readers one after the other, in the order it matched
them, so an observer (power_monitor, road_profile in realtime, the recorder) that a writer matched
first would delay every hop of the graph.  :class:`ReaderOrderGate` tells the observer when the
graph's own readers have been discovered; it is pure graph introspection, no message is exchanged.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

#: The graph's own readers of a topic (node names; a ``<name>_poll`` helper counts as ``<name>``).
FIRST_READERS: dict[str, tuple[str, ...]] = {
    "/halfcar/state": ("controller",),
    "/halfcar/command": ("plant_simulator",),
    "/halfcar/road": ("plant_simulator",),
}
#: How long after the first readers and the writer are seen an observer subscribes [s] (the writer
#: discovers the same readers at about the same time; this is its slack to match them first).
READER_ORDER_MARGIN_S = 0.3
#: An observer subscribes anyway after this long without the first readers (one log line) [s].
READER_ORDER_TIMEOUT_S = 5.0


class ReaderOrderGate:
    """Whether an observer may create its reader of ``topic`` yet (see :data:`FIRST_READERS`).

    ``ready()`` is true once a writer of the topic and every reader named in ``first`` have been
    discovered, for :data:`READER_ORDER_MARGIN_S`; or after ``timeout_s`` (``timed_out`` is then
    true).  Pure graph introspection: no message is exchanged.
    """

    def __init__(
        self,
        node: Any,
        topic: str,
        first: Sequence[str] | None = None,
        margin_s: float = READER_ORDER_MARGIN_S,
        timeout_s: float = READER_ORDER_TIMEOUT_S,
    ) -> None:
        self.node = node
        self.topic = topic
        self.first = tuple(FIRST_READERS.get(topic, ()) if first is None else first)
        self.margin_s = margin_s
        self.timeout_s = timeout_s
        self.started = time.monotonic()
        self.seen: float | None = None
        self.timed_out = False
        self._checked = -1.0

    def waited_text(self) -> str:
        """One line for the log: after whose readers the observer subscribed, and how long it waited."""
        waited = time.monotonic() - self.started
        if self.timed_out:
            missing = " / ".join(self.missing()) or "first readers"
            return (
                f"still missing on {self.topic} after {self.timeout_s:g} s: {missing}; "
                "subscribed anyway (the writer may deliver to this reader first)"
            )
        if not self.first:
            return f"subscribed {self.topic} ({waited:.2f} s after start)"
        return f"subscribed {self.topic} after {', '.join(self.first)}'s reader ({waited:.2f} s)"

    def missing(self) -> list[str]:
        """What has not been discovered yet: 'a writer' and/or the first readers' node names."""
        missing = [] if self.node.count_publishers(self.topic) >= 1 else ["a writer"]
        if self.first:
            infos = self.node.get_subscriptions_info_by_topic(self.topic)
            names = {info.node_name.removesuffix("_poll") for info in infos}
            missing += [name for name in self.first if name not in names]
        return missing

    def ready(self) -> bool:
        """Whether the observer may subscribe now (graph introspection at most every 20 ms)."""
        now = time.monotonic()
        if not self.first:
            return True
        if now - self._checked < 0.02:
            return False
        self._checked = now
        if self.missing():
            self.seen = None
            if now - self.started >= self.timeout_s:
                self.timed_out = True
                return True
            return False
        if self.seen is None:
            self.seen = now
        return now - self.seen >= self.margin_s
