"""Which steps of a step-indexed topic are missing: the ``k`` of each message, checked as it is recorded.

The plant's states, the road rows and the power rows are one message per step, k = 0..N, so a gap
in ``k`` is a lost message, and its steps say when.  (Commands and controller states may skip
steps in realtime, where the controller answers the newest state; they are checked by count
against what the controller published.)  Reading ``t`` and ``k`` costs one ``struct.unpack_from``
at the layout's fixed offset; a message of another shape is not looked at.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from halfcar_ros.topics import LAYOUTS, POWER, ROAD, STATE

#: The topics whose messages are every step's, in order.
EVERY_STEP: tuple[str, ...] = (STATE.name, ROAD.name, POWER.name)
#: Gaps kept per topic with their steps (later ones are counted only).
GAPS_KEPT = 100
_T_K = struct.Struct("<2d")


@dataclass
class Gap:
    """Steps ``first..last`` (inclusive) are missing; the message after them was at ``t_after``."""

    first: int
    last: int
    t_after: float

    @property
    def count(self) -> int:
        return self.last - self.first + 1

    def as_dict(self) -> dict[str, Any]:
        return {"first": self.first, "last": self.last, "count": self.count, "t_after": self.t_after}


@dataclass
class TopicSteps:
    """The steps seen of one topic."""

    offset: int
    width: int
    next_k: int = 0
    gaps: list[Gap] = field(default_factory=list)
    missing: int = 0
    out_of_order: int = 0

    def see(self, blob: bytes) -> None:
        if len(blob) != self.width:
            return
        t, k_value = _T_K.unpack_from(blob, self.offset)
        k = int(k_value)
        if k < self.next_k:
            self.out_of_order += 1
            return
        if k > self.next_k:
            self.missing += k - self.next_k
            if len(self.gaps) < GAPS_KEPT:
                self.gaps.append(Gap(self.next_k, k - 1, t))
        self.next_k = k + 1


class StepContinuity:
    """The gaps in ``k`` of the every-step topics recorded (:data:`EVERY_STEP`)."""

    def __init__(self, topics: Iterable[str] = EVERY_STEP) -> None:
        self.topics: dict[str, TopicSteps] = {}
        for name in topics:
            layout = LAYOUTS[name]
            offset = len(layout.cdr_prefix)
            self.topics[name] = TopicSteps(offset, offset + 8 * layout.size)

    def see(self, topic: str, blob: bytes) -> None:
        steps = self.topics.get(topic)
        if steps is not None:
            steps.see(blob)

    def report(self) -> dict[str, Any]:
        """``{topic: {"missing": n, "gaps": [...]}}`` for every topic with a gap."""
        return {
            name: {"missing": s.missing, "gaps": [g.as_dict() for g in s.gaps], "out_of_order": s.out_of_order}
            for name, s in self.topics.items()
            if s.missing or s.out_of_order
        }
