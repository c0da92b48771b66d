"""What a node counts and reports at shutdown: messages in and out, rejections, wall and CPU time."""

from __future__ import annotations

import time
from dataclasses import dataclass, field


@dataclass
class Counters:
    """What a node reports at shutdown."""

    msgs_in: int = 0
    msgs_out: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    deadline_misses: int = 0

    def reject(self, reason: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())


@dataclass
class Usage:
    """Wall and CPU time of a node: since it was created, since its first message, to its end."""

    wall_started: float = field(default_factory=time.monotonic)
    cpu_started: float = field(default_factory=time.process_time)
    cpu_first_message: float | None = None
    wall_finished: float | None = None
    cpu_finished: float | None = None

    def end(self) -> None:
        self.wall_finished = time.monotonic()
        self.cpu_finished = time.process_time()

    def report(self) -> dict[str, float]:
        end = self.wall_finished if self.wall_finished is not None else time.monotonic()
        cpu_end = self.cpu_finished if self.cpu_finished is not None else time.process_time()
        return {
            "wall_time_s": round(end - self.wall_started, 6),
            # CPU time of the whole process (every thread; in one process: every node) since the
            # node was created, to its end: the cost that competes for the cores
            "cpu_time_s": round(cpu_end - self.cpu_started, 6),
            # the same from the first message received (start-up and discovery left out)
            "cpu_time_running_s": round(cpu_end - (self.cpu_first_message or cpu_end), 6),
        }
