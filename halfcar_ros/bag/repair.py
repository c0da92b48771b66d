"""``bag_repair``: turn a recording cut short (SIGKILL, power loss) into a complete rosbag2 bag.

Repair keeps every complete message up to the first incomplete record (:mod:`~halfcar_ros.bag.recover`)
and writes a complete MCAP file (under a temporary name, fsync'd, then put in place; the original is
kept as ``<name>.mcap.incomplete``) and a new ``metadata.yaml``.  A complete bag only gets its
``metadata.yaml`` rebuilt if that is missing, provisional or wrong.  What is kept and from where:
doc/recording-and-analysis.md, "Repair".
"""

from __future__ import annotations

import mmap
import os
from pathlib import Path
from typing import Any

from halfcar_ros.bag.mcap_records import MAGIC
from halfcar_ros.bag.mcap_writer import McapWriter
from halfcar_ros.bag.metadata import (
    MCAP_CUSTOM_DATA_RECORD,
    MCAP_ROSBAG2_RECORD,
    PROVISIONAL_MARK,
    TopicInfo,
    build_metadata,
    dump_metadata,
    load_metadata_text,
    parse_qos,
)
from halfcar_ros.bag.recover import Message, Recovered, recover
from halfcar_ros.bag.repair_report import FileRepair, RepairReport
from halfcar_ros.bag.writer import BagError, write_atomic

BACKUP_SUFFIX = ".incomplete"


def repair_bag(path: str | os.PathLike[str], keep_original: bool = True) -> RepairReport:
    """Repair the bag directory ``path`` in place (see the module docstring); returns what was done.

    Raises :class:`BagError` if ``path`` is not a bag directory (no metadata.yaml and no .mcap).
    """
    bag = Path(path)
    if not bag.is_dir():
        what = "a file; bag_repair takes the bag's folder" if bag.exists() else "no such directory"
        raise BagError(bag, f"not a bag directory ({what})")
    info, _provisional, reason = _read_existing_metadata(bag)
    file = _the_mcap_file(bag, info)
    report = RepairReport(bag)
    rep = FileRepair(file.name, size=file.stat().st_size)
    report.files.append(rep)
    rec = _recover_file(file, rep)
    if rep.complete and rep.bad_chunks:
        # a finished file with damaged chunks is corruption, not a recording cut short: leave it as it is
        raise BagError(
            file,
            f"complete MCAP file with {rep.bad_chunks} corrupt chunk(s) (CRC mismatch or undecodable): "
            "the data are damaged, not cut short, and bag_repair cannot restore them; nothing changed",
        )
    kept = _kept_messages(rec, rep)
    report.start_ns = min(m[2] for m in kept) if kept else 0
    report.end_ns = max(m[2] for m in kept) if kept else 0
    topics = _topic_infos(rec, rep)
    doc = build_metadata(topics, file.name, report.start_ns, report.end_ns, len(kept), _custom_data(info, rec))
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


def _looks_like_mcap_prefix(head: bytes) -> bool:
    n = min(len(head), len(MAGIC))
    return head[:n] == MAGIC[:n]  # an empty file is a recording killed before its first write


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


def _the_mcap_file(bag: Path, info: dict[str, Any] | None) -> Path:
    """The bag's one MCAP file (:class:`BagError` if there is none or more than one)."""
    files = _mcap_files(bag, info)
    if not files:
        raise BagError(bag, "not a bag directory: no .mcap file in it")
    if len(files) != 1:
        raise BagError(bag, f"{len(files)} MCAP files: bag_repair supports one-file bags (as BagWriter writes)")
    return files[0]


def _recover_file(file: Path, rep: FileRepair) -> Recovered:
    """What ``file`` still holds (:func:`recover`); :class:`BagError` if it does not start like MCAP."""
    with open(file, "rb") as f:
        if not _looks_like_mcap_prefix(f.read(len(MAGIC))):
            raise BagError(file, "not an MCAP file (no MCAP magic at the start)")
        if rep.size < len(MAGIC) + 9:
            rep.incomplete_bytes = rep.size
            return Recovered()
        mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        try:
            return recover(memoryview(mm), rep)
        finally:
            try:
                mm.close()
            except BufferError:
                pass


def _kept_messages(rec: Recovered, rep: FileRepair) -> list[Message]:
    """The recovered messages whose channel is known (the others are counted as orphans), counted per topic."""
    kept = [m for m in rec.messages if m[0] in rec.channels]
    rep.orphans = len(rec.messages) - len(kept)
    rep.messages = len(kept)
    topic_of = {cid: ch.topic for cid, ch in rec.channels.items()}
    for cid, _seq, _log_time, _pub, _data in kept:
        t = topic_of[cid]
        rep.per_topic[t] = rep.per_topic.get(t, 0) + 1
    return kept


def _topic_infos(rec: Recovered, rep: FileRepair) -> list[TopicInfo]:
    """One :class:`TopicInfo` per recovered topic (type, offered QoS, hash, message count), the first channel's."""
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
    return list(topics.values())


def _custom_data(info: dict[str, Any] | None, rec: Recovered) -> dict[str, str] | None:
    """The run's ``custom_data``: from the old metadata.yaml, else from the MCAP file's own record."""
    custom: dict[str, str] | None = None
    if info is not None and isinstance(info.get("custom_data"), dict):
        custom = {str(k): str(v) for k, v in info["custom_data"].items()}
    else:
        for name, values in rec.metadata:
            if name == MCAP_CUSTOM_DATA_RECORD:
                custom = dict(values)
    return custom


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
    rec: Recovered,
    kept: list[Message],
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
