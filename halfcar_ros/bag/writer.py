"""``BagWriter``: a rosbag2 directory (metadata.yaml version 9 + one MCAP file), fast and crash safe.

A bag ``runs/x`` is ``runs/x/metadata.yaml`` and ``runs/x/x_0.mcap`` (doc/recording-and-analysis.md
has the format).  Messages go into an in-memory chunk that is written complete and flushed when it
reaches ``chunk_size`` bytes or when its oldest message is ``flush_interval`` seconds old (checked on
every :meth:`BagWriter.write` and by :meth:`BagWriter.poll`, which a recorder calls while no
messages arrive), so a SIGKILL loses at most the last ``flush_interval``.  Channel records and
``custom_data`` are in the MCAP file as soon as they are added, so the MCAP file alone is enough
for ``bag_repair``; ``metadata.yaml`` is provisional until :meth:`close`.  Timestamps are integer
nanoseconds (``log_time`` = receive time; ``publish_time`` defaults to it).
"""

from __future__ import annotations

import os
import struct
import tempfile
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

from halfcar_ros.bag.mcap_records import MESSAGE_HEADER, OP_MESSAGE
from halfcar_ros.bag.mcap_writer import McapWriter, OpenChannel
from halfcar_ros.bag.metadata import (
    CLOCK_QOS,
    DEFAULT_QOS,
    MCAP_CUSTOM_DATA_RECORD,
    MCAP_PROFILE,
    MCAP_ROSBAG2_RECORD,
    MESSAGE_ENCODING,
    PROVISIONAL_MARK,
    SCHEMA_ENCODING,
    QosProfile,
    TopicInfo,
    build_metadata,
    dump_metadata,
    qos_list_to_yaml,
)
from halfcar_ros.bag.msgdefs import message_definition
from halfcar_ros.bag.msgdefs import type_hash as lookup_type_hash
from halfcar_ros.core.params import ParamError
from halfcar_ros.topics import CLOCK_TOPIC, CLOCK_TYPE

_pack_message_header = MESSAGE_HEADER.pack


class BagError(ParamError):
    """A bag cannot be written or read as asked (one-line message; command-line tools exit 2)."""

    def __init__(self, path: str | os.PathLike[str], message: str) -> None:
        super().__init__(str(path), "", message)


def check_output_dir(path: str | os.PathLike[str]) -> Path:
    """Raise :class:`BagError` unless ``path`` can become a new bag directory (it must not exist)."""
    out = Path(path)
    if out.exists() or out.is_symlink():
        raise BagError(out, "output bag directory already exists; choose a new path (bags are never overwritten)")
    parent = out.absolute().parent
    probe = parent
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        raise BagError(out, f"cannot create the bag directory: {probe} is not a directory")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise BagError(out, f"cannot create the bag directory: {probe} is not writable")
    # os.access says yes to root everywhere, also where no folder can be made (/proc, a read-only
    # mount): try it, so the error comes before a run rather than after it
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".halfcar_probe_", dir=probe))
    except OSError as exc:
        raise BagError(out, f"cannot create the bag directory in {probe} ({exc.strerror})") from None
    return out


def write_atomic(path: Path, text: str, fsync: bool = True) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename (never a half-written file)."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        if fsync:
            os.fsync(f.fileno())
    os.replace(tmp, path)


class BagWriter:
    """Write a rosbag2 MCAP bag.

    >>> with BagWriter("runs/x", custom_data={"halfcar_ros.mode": "offline"}) as bag:
    ...     bag.add_topic("/halfcar/state", "std_msgs/msg/Float64MultiArray")
    ...     bag.write("/halfcar/state", 0, STATE.encode(row))

    ``path`` must not exist (:class:`BagError`; a bag is never overwritten).  Parent directories
    are created.  ``custom_data`` is the string map of ``metadata.yaml``.  ``compression`` is the
    MCAP chunk compression (``none``, ``zstd``, ``lz4``).  ``fsync`` forces every flushed chunk to
    disk (protects against power loss as well as against a killed process).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        custom_data: Mapping[str, str] | None = None,
        flush_interval: float = 1.0,
        chunk_size: int = 1 << 20,
        compression: str = "none",
        fsync: bool = True,
    ) -> None:
        self.path = check_output_dir(path)
        for key, value in (custom_data or {}).items():
            if not isinstance(key, str) or not isinstance(value, str):
                raise BagError(self.path, f"custom_data must map strings to strings, got {key!r}: {value!r}")
        if not flush_interval > 0:
            raise BagError(self.path, f"flush_interval must be > 0 s, got {flush_interval}")
        self.custom_data: dict[str, str] = dict(custom_data or {})
        self.flush_interval = float(flush_interval)
        self.fsync = fsync
        try:
            self.path.mkdir(parents=True, exist_ok=False)
        except FileExistsError:
            raise BagError(self.path, "output bag directory already exists; bags are never overwritten") from None
        except OSError as exc:
            raise BagError(self.path, f"cannot create the bag directory: {exc.strerror or exc}") from None
        self.file_name = f"{self.path.name}_0.mcap"
        try:
            self._mcap = McapWriter(self.path / self.file_name, MCAP_PROFILE, chunk_size, compression, fsync=fsync)
        except (OSError, ValueError) as exc:
            raise BagError(self.path, f"cannot create {self.file_name}: {exc}") from None
        self._topics: dict[str, TopicInfo] = {}
        self._channel_ids: dict[str, int] = {}
        self._open_channels: dict[str, OpenChannel] = {}
        self._buf = self._mcap.chunk_buffer
        self._chunk_limit = chunk_size
        self._schema_ids: dict[str, int] = {}
        self._deadline = 0.0
        self.closed = False
        self._metadata_dirty = False
        if self.custom_data:
            self._mcap.add_metadata(MCAP_CUSTOM_DATA_RECORD, self.custom_data)
        self._write_metadata(provisional=True)

    # ------------------------------------------------------------------ topics
    def add_topic(
        self,
        name: str,
        msgtype: str,
        qos: QosProfile | Sequence[QosProfile] | None = None,
        msgdef: str | None = None,
        type_hash: str | None = None,
    ) -> None:
        """Declare a topic.  ``qos``: the offered profile(s) (default rclpy's, keep last 1 for /clock).

        ``msgdef`` is the ros2msg text with dependencies and ``type_hash`` the RIHS01 hash; by
        default both come from :mod:`halfcar_ros.bag.msgdefs` (built in for Float64MultiArray and
        Clock, looked up in the installed interface packages for any other type).
        """
        if self.closed:
            raise BagError(self.path, "bag is closed")
        if name in self._topics:
            if self._topics[name].msgtype != msgtype:
                raise BagError(self.path, f"topic {name} already added with type {self._topics[name].msgtype}")
            return
        if msgdef is None:
            try:
                msgdef = message_definition(msgtype)
            except LookupError as exc:
                raise BagError(self.path, f"no message definition for {msgtype} ({exc}); pass msgdef=") from None
        if qos is None:
            is_clock = name == CLOCK_TOPIC and msgtype == CLOCK_TYPE
            profiles: tuple[QosProfile, ...] = (CLOCK_QOS if is_clock else DEFAULT_QOS,)
        elif isinstance(qos, QosProfile):
            profiles = (qos,)
        else:
            profiles = tuple(qos)
        type_hash = lookup_type_hash(msgtype) if type_hash is None else type_hash
        schema_id = self._schema_ids.get(msgtype)
        if schema_id is None:
            schema_id = len(self._schema_ids) + 1
            self._mcap.add_schema(schema_id, msgtype, SCHEMA_ENCODING, msgdef.encode("utf-8"))
            self._schema_ids[msgtype] = schema_id
        channel_id = len(self._channel_ids) + 1
        self._mcap.add_channel(
            channel_id,
            schema_id,
            name,
            MESSAGE_ENCODING,
            {"offered_qos_profiles": qos_list_to_yaml(profiles), "topic_type_hash": type_hash},
        )
        self._channel_ids[name] = channel_id
        self._open_channels[name] = self._mcap.channel(channel_id)
        self._topics[name] = TopicInfo(name, msgtype, profiles, type_hash)
        self._mcap.flush()  # the Channel record is in the file now (repair needs nothing else)
        self._metadata_dirty = True  # provisional metadata.yaml rewritten at the next flush

    @property
    def topics(self) -> dict[str, TopicInfo]:
        return dict(self._topics)

    # ------------------------------------------------------------------ messages
    def write(self, topic: str, timestamp_ns: int, data: bytes, publish_time_ns: int | None = None) -> None:
        """Append one serialized (CDR) message of ``topic`` (added before) received at ``timestamp_ns``.

        ``data`` may come straight from an rclpy raw subscription (bytes); it is stored as is.
        This is the hot path: it packs the MCAP Message record into the open chunk itself (the
        record layout is :data:`~halfcar_ros.bag.mcap_records.MESSAGE_HEADER`, as in
        :meth:`McapWriter.add_message`), then closes the chunk if it is full or due.
        """
        ch = self._open_channels.get(topic)
        if ch is None:
            raise BagError(self.path, f"topic {topic} was not added (call add_topic first)")
        buf = self._buf
        if not buf:  # a new chunk starts: its oldest message is this one
            self._deadline = time.monotonic() + self.flush_interval
        offset = len(buf)
        seq = ch.sequence
        ch.sequence = (seq + 1) & 0xFFFFFFFF
        try:
            buf += _pack_message_header(
                OP_MESSAGE, 22 + len(data), ch.channel_id, seq, timestamp_ns,
                timestamp_ns if publish_time_ns is None else publish_time_ns,
            )  # fmt: skip
        except struct.error:
            raise BagError(self.path, f"timestamp {timestamp_ns} is not an integer in [0, 2^64) ns") from None
        buf += data
        index = ch.index
        index.append(timestamp_ns)
        index.append(offset)
        if offset >= self._chunk_limit or time.monotonic() >= self._deadline:
            self.flush()

    def write_many(self, topic: str, timestamps_ns: Sequence[int], blobs: Sequence[bytes]) -> None:
        """Append many messages of one topic (same rules as :meth:`write`)."""
        if len(timestamps_ns) != len(blobs):
            raise ValueError(f"{len(timestamps_ns)} timestamps for {len(blobs)} messages")
        write = self.write
        for t, blob in zip(timestamps_ns, blobs, strict=True):
            write(topic, int(t), blob)

    def poll(self) -> None:
        """Flush the open chunk if its oldest message is ``flush_interval`` old (call from a timer)."""
        if (self._buf and time.monotonic() >= self._deadline) or self._metadata_dirty:
            self.flush()

    def flush(self) -> None:
        """Write the open chunk to the file now (complete, flushed, fsync'd if ``fsync``)."""
        self._mcap.close_chunk()
        if self._metadata_dirty:
            self._write_metadata(provisional=True)

    def update_custom_data(self, values: Mapping[str, str]) -> None:
        """Add or replace ``custom_data`` entries during the recording: a new MCAP Metadata record
        (the last one wins, also for ``bag_repair``) and metadata.yaml at the next flush."""
        if self.closed:
            raise BagError(self.path, "bag is closed")
        self.custom_data.update({str(k): str(v) for k, v in values.items()})
        self._mcap.add_metadata(MCAP_CUSTOM_DATA_RECORD, self.custom_data)
        self._metadata_dirty = True

    @property
    def message_count(self) -> int:
        """Messages written so far (flushed or pending)."""
        return self._mcap.message_count + sum(len(ch.index) // 2 for ch in self._mcap._channels.values())

    # ------------------------------------------------------------------ close
    def close(self) -> None:
        """Write the last chunk, the MCAP summary and the final metadata.yaml."""
        if self.closed:
            return
        self._mcap.close_chunk()
        # as rosbag2's MCAP plugin does at close: the metadata map itself (without the metadata.yaml wrapper)
        inner = self._metadata_doc()["rosbag2_bagfile_information"]
        self._mcap.add_metadata(MCAP_ROSBAG2_RECORD, {"serialized_metadata": dump_metadata(inner)})
        self._mcap.finish()
        self._write_metadata(provisional=False)
        self.closed = True

    def abandon(self) -> None:
        """Close the file without summary or final metadata (what a crash leaves; for tests)."""
        self._mcap.abandon()
        self.closed = True

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    # ------------------------------------------------------------------ metadata
    def _metadata_doc(self) -> dict[str, Any]:
        m = self._mcap
        counts = m.channel_counts
        topics = [
            TopicInfo(t.name, t.msgtype, t.offered_qos_profiles, t.type_description_hash,
                      message_count=counts.get(self._channel_ids[t.name], 0))
            for t in self._topics.values()
        ]  # fmt: skip
        return build_metadata(topics, self.file_name, m.start_time, m.end_time, m.message_count, self.custom_data)

    def _write_metadata(self, provisional: bool) -> None:
        self._metadata_dirty = False
        doc = self._metadata_doc()
        text = dump_metadata(doc)
        if provisional:
            text = (
                f"{PROVISIONAL_MARK}: written when the recording started; the final version is written at close.\n"
                "# If this line is still here the recording did not finish: run `bag_repair <this bag>`.\n" + text
            )
        write_atomic(self.path / "metadata.yaml", text, fsync=self.fsync)
