"""``bag_repair``: turn a recording cut short (SIGKILL, power loss) into a complete rosbag2 bag.

A killed :class:`~halfcar_ros.bag.writer.BagWriter` leaves an MCAP file without DataEnd, summary
and footer, whose chunks are complete except possibly the last one, and a provisional (or no)
``metadata.yaml``.  Repair keeps every complete message up to the first incomplete record and
writes a complete MCAP file (under a temporary name, fsync'd, then put in place; the original is
kept as ``<name>.mcap.incomplete``) and a new ``metadata.yaml``.  A complete bag only gets its
``metadata.yaml`` rebuilt if that is missing, provisional or wrong.  What is kept and from where:
doc/recording-and-analysis.md, "Repair".
"""

from __future__ import annotations

import mmap
import os
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from halfcar_ros.bag.mcap_records import (
    MAGIC,
    OP_CHANNEL,
    OP_CHUNK,
    OP_MESSAGE,
    OP_METADATA,
    OP_SCHEMA,
    Channel,
    Chunk,
    McapFormatError,
    Schema,
    parse_channel,
    parse_chunk,
    parse_message,
    parse_metadata,
    parse_schema,
)
from halfcar_ros.bag.mcap_scan import iter_chunk_records, scan
from halfcar_ros.bag.mcap_writer import McapWriter
from halfcar_ros.bag.metadata import (
    MCAP_CUSTOM_DATA_RECORD,
    MCAP_ROSBAG2_RECORD,
    TopicInfo,
    build_metadata,
    dump_metadata,
    load_metadata_text,
    parse_qos,
)
from halfcar_ros.bag.writer import BagError, write_atomic

BACKUP_SUFFIX = ".incomplete"
PROVISIONAL_MARK = "# PROVISIONAL"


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


@dataclass
class _Recovered:
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: list[tuple[str, dict[str, str]]] = field(default_factory=list)
    messages: list[tuple[int, int, int, int, bytes]] = field(default_factory=list)  # cid, seq, log, pub, data


def _looks_like_mcap_prefix(head: bytes) -> bool:
    n = min(len(head), len(MAGIC))
    return head[:n] == MAGIC[:n]  # an empty file is a recording killed before its first write


def _recover(buf: memoryview, rep: FileRepair) -> _Recovered:
    out = _Recovered()
    if len(buf) < len(MAGIC) + 9:  # cut inside the magic or header: nothing to recover
        rep.incomplete_bytes = len(buf)
        return out
    try:
        result = scan(buf)
    except McapFormatError:  # header record incomplete
        rep.incomplete_bytes = len(buf)
        return out
    rep.complete = result.has_footer
    rep.incomplete_bytes = result.incomplete_bytes

    def take_records(records: memoryview) -> tuple[int, int]:
        """Messages taken, and the end of the last complete record."""
        n = 0
        last = 0
        for opcode, start, end in iter_chunk_records(records):
            last = end
            content = records[start:end]
            if opcode == OP_MESSAGE:
                cid, seq, log_time, pub_time, data = parse_message(content)
                out.messages.append((cid, seq, log_time, pub_time, bytes(data)))
                n += 1
            elif opcode == OP_SCHEMA:
                s = parse_schema(content)
                out.schemas.setdefault(s.id, s)
            elif opcode == OP_CHANNEL:
                c = parse_channel(content)
                out.channels.setdefault(c.id, c)
        return n, last

    for opcode, start, end in result.records:
        content = buf[start:end]
        if opcode == OP_SCHEMA:
            s = parse_schema(content)
            out.schemas.setdefault(s.id, s)
        elif opcode == OP_CHANNEL:
            c = parse_channel(content)
            out.channels.setdefault(c.id, c)
        elif opcode == OP_METADATA:
            out.metadata.append(parse_metadata(content))
        elif opcode == OP_MESSAGE:
            cid, seq, log_time, pub_time, data = parse_message(content)
            out.messages.append((cid, seq, log_time, pub_time, bytes(data)))
        elif opcode == OP_CHUNK:
            try:
                chunk = parse_chunk(content)
                records = chunk.decompressed()
            except Exception:
                rep.bad_chunks += 1
                continue
            if chunk.uncompressed_crc and zlib.crc32(records) != chunk.uncompressed_crc:
                rep.bad_chunks += 1
                continue
            take_records(memoryview(records))
            rep.chunks += 1
    if result.truncated_chunk is not None:
        start, end = result.truncated_chunk
        partial: Chunk | None
        try:
            partial = parse_chunk(buf[start:end], complete=False)
        except (struct.error, McapFormatError, UnicodeDecodeError, IndexError):
            partial = None
        if partial is not None and partial.compression == "":
            rep.partial_chunk_messages, last = take_records(partial.records)
            rep.incomplete_bytes = len(partial.records) - last
    return out


def _mcap_files(bag: Path, info: dict[str, Any] | None) -> list[Path]:
    if info is not None:
        paths = info.get("relative_file_paths")
        if isinstance(paths, list) and paths:
            listed = [bag / Path(str(p)).name for p in paths]
            if all(p.is_file() for p in listed):
                return listed
    return sorted(p for p in bag.glob("*.mcap") if p.is_file())


def _read_existing_metadata(bag: Path) -> tuple[dict[str, Any] | None, bool, str]:
    """(metadata map or None, provisional?, reason it is not usable)."""
    meta = bag / "metadata.yaml"
    if not meta.is_file():
        return None, False, "metadata.yaml was missing"
    text = meta.read_text(encoding="utf-8", errors="replace")
    try:
        info = load_metadata_text(text, str(meta))
    except ValueError:
        return None, False, "metadata.yaml was unreadable"
    if text.startswith(PROVISIONAL_MARK):
        return info, True, "metadata.yaml was provisional"
    return info, False, ""


def repair_bag(path: str | os.PathLike[str], keep_original: bool = True) -> RepairReport:
    """Repair the bag directory ``path`` in place (see the module docstring); returns what was done.

    Raises :class:`BagError` if ``path`` is not a bag directory (no metadata.yaml and no .mcap).
    """
    bag = Path(path)
    if not bag.is_dir():
        what = "a file; bag_repair takes the bag's folder" if bag.exists() else "no such directory"
        raise BagError(bag, f"not a bag directory ({what})")
    info, _provisional, reason = _read_existing_metadata(bag)
    files = _mcap_files(bag, info)
    if not files:
        raise BagError(bag, "not a bag directory: no .mcap file in it")
    if len(files) != 1:
        raise BagError(bag, f"{len(files)} MCAP files: bag_repair supports one-file bags (as BagWriter writes)")
    file = files[0]
    report = RepairReport(bag)
    rep = FileRepair(file.name, size=file.stat().st_size)
    report.files.append(rep)
    with open(file, "rb") as f:
        if not _looks_like_mcap_prefix(f.read(len(MAGIC))):
            raise BagError(file, "not an MCAP file (no MCAP magic at the start)")
        if rep.size >= len(MAGIC) + 9:
            mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
            try:
                rec = _recover(memoryview(mm), rep)
            finally:
                try:
                    mm.close()
                except BufferError:
                    pass
        else:
            rec = _Recovered()
            rep.incomplete_bytes = rep.size
    if rep.complete and rep.bad_chunks:
        # a finished file with damaged chunks is corruption, not a recording cut short: leave it as it is
        raise BagError(
            file,
            f"complete MCAP file with {rep.bad_chunks} corrupt chunk(s) (CRC mismatch or undecodable): "
            "the data are damaged, not cut short, and bag_repair cannot restore them; nothing changed",
        )
    kept = [m for m in rec.messages if m[0] in rec.channels]
    rep.orphans = len(rec.messages) - len(kept)
    rep.messages = len(kept)
    topic_of = {cid: ch.topic for cid, ch in rec.channels.items()}
    start, end = 2**64 - 1, 0
    for cid, _seq, log_time, _pub, _data in kept:
        t = topic_of[cid]
        rep.per_topic[t] = rep.per_topic.get(t, 0) + 1
        start = min(start, log_time)
        end = max(end, log_time)
    topics: dict[str, TopicInfo] = {}
    for ch in rec.channels.values():
        schema = rec.schemas.get(ch.schema_id)
        try:
            qos = tuple(parse_qos(ch.metadata.get("offered_qos_profiles", "")))
        except ValueError:
            qos = ()
        if ch.topic not in topics:
            topics[ch.topic] = TopicInfo(
                ch.topic,
                schema.name if schema is not None else "",
                qos,
                ch.metadata.get("topic_type_hash", ""),
                message_count=rep.per_topic.get(ch.topic, 0),
            )
    custom: dict[str, str] | None = None
    if info is not None and isinstance(info.get("custom_data"), dict):
        custom = {str(k): str(v) for k, v in info["custom_data"].items()}
    else:
        for name, values in rec.metadata:
            if name == MCAP_CUSTOM_DATA_RECORD:
                custom = dict(values)
    report.start_ns = start if kept else 0
    report.end_ns = end if kept else 0
    doc = build_metadata(list(topics.values()), file.name, report.start_ns, report.end_ns, len(kept), custom)
    if not rep.complete:
        _rewrite(file, rec, kept, rep, keep_original, dump_metadata(doc["rosbag2_bagfile_information"]))
        reason = reason or "the MCAP file was rewritten"
    if not reason and not _consistent(info, doc):
        reason = "metadata.yaml disagreed with the MCAP file"
    if reason:
        write_atomic(bag / "metadata.yaml", dump_metadata(doc))
        report.metadata_rebuilt = True
        report.metadata_reason = reason
    return report


def _consistent(info: dict[str, Any] | None, doc: dict[str, Any]) -> bool:
    if info is None:
        return False
    new = doc["rosbag2_bagfile_information"]
    assert isinstance(new, dict)
    try:
        old_counts = {
            e["topic_metadata"]["name"]: int(e["message_count"]) for e in info.get("topics_with_message_count") or []
        }
        new_counts = {e["topic_metadata"]["name"]: e["message_count"] for e in new["topics_with_message_count"]}
        return bool(
            info.get("version") == new["version"]
            and int(info.get("message_count", -1)) == new["message_count"]
            and old_counts == new_counts
        )
    except (KeyError, TypeError, ValueError):
        return False


def _rewrite(
    file: Path,
    rec: _Recovered,
    kept: list[tuple[int, int, int, int, bytes]],
    rep: FileRepair,
    keep_original: bool,
    serialized_metadata: str,
) -> None:
    """Write the recovered content to a temporary MCAP file, then swap it in for ``file``."""
    tmp = file.with_name(file.name + ".repairing")
    if tmp.exists():
        tmp.unlink()  # left by an interrupted repair: the original is still in place
    profile = "ros2"
    writer = McapWriter(tmp, profile=profile, fsync=False)
    try:
        used_schemas = {ch.schema_id for ch in rec.channels.values()}
        for sid, s in sorted(rec.schemas.items()):
            if sid in used_schemas:
                writer.add_schema(sid, s.name, s.encoding, s.data)
        for cid, ch in sorted(rec.channels.items()):
            writer.add_channel(cid, ch.schema_id, ch.topic, ch.message_encoding, ch.metadata)
        for name, values in rec.metadata:
            if name != MCAP_ROSBAG2_RECORD:
                writer.add_metadata(name, values)
        add = writer.add_message
        for cid, seq, log_time, pub_time, data in kept:
            add(cid, log_time, data, pub_time, seq)
        writer.add_metadata(MCAP_ROSBAG2_RECORD, {"serialized_metadata": serialized_metadata})
        writer.fsync = True
        writer.finish()
    except BaseException:
        writer.abandon()
        tmp.unlink(missing_ok=True)
        raise
    if keep_original:
        backup = file.with_name(file.name + BACKUP_SUFFIX)
        n = 1
        while backup.exists():
            backup = file.with_name(f"{file.name}{BACKUP_SUFFIX}.{n}")
            n += 1
        os.replace(file, backup)
        rep.backup = backup.name
    os.replace(tmp, file)
    dir_fd = os.open(file.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)
    rep.rewritten = True
