"""What ``bag_repair`` found and did, per MCAP file and for the bag, and its report to the user.

:class:`FileRepair` is filled while a file is read back (:mod:`~halfcar_ros.bag.recover`) and
rewritten (:mod:`~halfcar_ros.bag.repair`); :meth:`RepairReport.summary` is what the command
prints.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class FileRepair:
    """What repair found and did for one MCAP file."""

    name: str
    size: int = 0
    complete: bool = False  # the file had its footer already
    messages: int = 0
    per_topic: dict[str, int] = field(default_factory=dict)
    chunks: int = 0
    partial_chunk_messages: int = 0  # complete messages recovered from a chunk cut off at the end
    bad_chunks: int = 0  # chunks dropped (CRC mismatch or undecompressable)
    orphans: int = 0  # messages of channels whose Channel record was lost
    incomplete_bytes: int = 0  # bytes at the end that were not part of a complete record
    rewritten: bool = False
    backup: str | None = None


@dataclass
class RepairReport:
    bag: Path
    files: list[FileRepair] = field(default_factory=list)
    metadata_rebuilt: bool = False
    metadata_reason: str = ""
    start_ns: int = 0
    end_ns: int = 0

    @property
    def messages(self) -> int:
        return sum(f.messages for f in self.files)

    @property
    def changed(self) -> bool:
        return self.metadata_rebuilt or any(f.rewritten for f in self.files)

    def summary(self) -> str:
        """Several lines: what was found, recovered and written."""
        lines = []
        for f in self.files:
            if f.complete:
                lines.append(f"{f.name}: complete MCAP file ({f.messages} messages), left unchanged")
                continue
            topics = ", ".join(f"{t} {n}" for t, n in sorted(f.per_topic.items())) or "none"
            lines.append(
                f"{f.name}: recording cut short (no MCAP summary/footer); recovered {f.messages} complete messages "
                f"({topics}) from {f.chunks} complete chunks"
                + (
                    f" and {f.partial_chunk_messages} from a chunk cut off at the end"
                    if f.partial_chunk_messages
                    else ""
                )
            )
            lines.append(f"{f.name}: {f.incomplete_bytes} bytes at the end of the file were incomplete and dropped")
            if f.bad_chunks:
                lines.append(f"{f.name}: {f.bad_chunks} corrupt chunks dropped")
            if f.orphans:
                lines.append(f"{f.name}: {f.orphans} messages dropped: their channel definition was lost")
            if f.rewritten:
                lines.append(
                    f"{f.name}: rewritten with summary and footer"
                    + (f"; original kept as {f.backup}" if f.backup else "; original removed")
                )
        if self.metadata_rebuilt:
            duration = (self.end_ns - self.start_ns) * 1e-9 if self.messages else 0.0
            lines.append(
                f"metadata.yaml rebuilt ({self.metadata_reason}): version 9, {self.messages} messages, "
                f"{duration:.3f} s from {self.start_ns} ns"
            )
        elif not self.changed:
            lines.append("metadata.yaml is complete and consistent: nothing to repair")
        return "\n".join(lines)
