"""Fast loading of rosbag2 MCAP bags into numpy: every message of a topic decoded at once.

``load_bag(path)`` returns a :class:`Bag` with, per topic, ``{field: 1-D float64 array}`` keyed by
the field names of the layout label the messages carry (``layout.dim[0].label``), so a bag is read
without knowing the layouts in advance.  ``/clock`` becomes ``{"t", "sec", "nanosec"}`` and
``std_msgs/msg/String`` topics ``{"data": object array of str}``.

It is fast because it never decodes one message at a time: the MCAP file is memory-mapped, each
chunk's MessageIndex records give every message's offset, and numpy gathers the lengths, log times
and payloads of a channel in one indexing operation.  All messages of a ``Float64MultiArray`` topic
share one CDR prefix, compared once for all rows (skipping the alignment padding, which rclpy's
serializer does not zero), and the float64 payload is one ``view``.  Messages whose layout differs
fall back to :func:`halfcar_ros.topics.decode_float64_multi_array`; chunks without message indexes
(other writers) are parsed record by record.
"""

from __future__ import annotations

import functools
import mmap
import os
import struct
import zlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from numpy.lib.stride_tricks import as_strided

from halfcar_ros.bag.mcap_records import (
    MESSAGE_DATA_OFFSET,
    OP_CHANNEL,
    OP_CHUNK,
    OP_MESSAGE,
    OP_MESSAGE_INDEX,
    OP_METADATA,
    OP_SCHEMA,
    Channel,
    McapFormatError,
    Schema,
    parse_channel,
    parse_chunk,
    parse_message,
    parse_message_index,
    parse_metadata,
    parse_schema,
)
from halfcar_ros.bag.mcap_scan import iter_chunk_records, scan
from halfcar_ros.bag.metadata import (
    KEY_PARAMS,
    MCAP_CUSTOM_DATA_RECORD,
    QosProfile,
    load_metadata_text,
    parse_qos,
    yaml_load,
)
from halfcar_ros.bag.writer import BagError
from halfcar_ros.core.params import Params, params_from_mapping
from halfcar_ros.topics import (
    CLOCK_TYPE,
    FLOAT64_MULTI_ARRAY,
    LAYOUTS,
    STRING_TYPE,
    TopicLayout,
    decode_float64_multi_array,
    layout_for_label,
)

U8Array = npt.NDArray[np.uint8]
PROVISIONAL_MARK = "# PROVISIONAL"


@dataclass
class Bag:
    """A loaded bag.  ``topics[name][field]`` is a 1-D array; ``rows[name]`` the (n, size) array."""

    path: Path
    metadata: dict[str, Any]  # the rosbag2_bagfile_information map ({} for a bare .mcap file)
    custom_data: dict[str, str]
    topics: dict[str, dict[str, npt.NDArray[Any]]] = field(default_factory=dict)
    rows: dict[str, npt.NDArray[np.float64]] = field(default_factory=dict)
    layouts: dict[str, TopicLayout] = field(default_factory=dict)
    timestamps: dict[str, npt.NDArray[np.int64]] = field(default_factory=dict)  # log time [ns]
    msgtypes: dict[str, str] = field(default_factory=dict)
    qos_text: dict[str, str] = field(default_factory=dict)  # offered_qos_profiles of each MCAP channel (YAML)
    skipped: dict[str, str] = field(default_factory=dict)  # topics not decoded, and why

    @functools.cached_property
    def qos(self) -> dict[str, list[QosProfile]]:
        """Offered QoS profiles of each topic (parsed on first use: YAML is slow)."""
        out: dict[str, list[QosProfile]] = {}
        for topic, text in self.qos_text.items():
            try:
                out[topic] = parse_qos(text)
            except ValueError:
                out[topic] = []
        return out

    @property
    def message_count(self) -> int:
        return int(sum(len(t) for t in self.timestamps.values()))

    @property
    def params_yaml(self) -> str | None:
        """The run's parameters as a params-file text, if the recorder stored them."""
        return self.custom_data.get(KEY_PARAMS)

    def params(self) -> Params:
        """The run's validated core parameters from ``custom_data`` (BagError if the bag has none).

        A CSV road must still exist at its recorded (absolute) path: the parameters are validated
        exactly as when the run was made.
        """
        text = self.params_yaml
        if text is None:
            raise BagError(self.path, f"custom_data has no {KEY_PARAMS} (not recorded by halfcar_ros?)")
        source = f"{self.path}: custom_data {KEY_PARAMS}"
        try:
            doc = yaml_load(text)
        except Exception as exc:
            raise BagError(self.path, f"{KEY_PARAMS} is not valid YAML: {' '.join(str(exc).split())}") from None
        flat: dict[str, object] = {}
        if isinstance(doc, dict):
            for section in doc.values():  # "/**" (and node sections, which dump_params_yaml does not write)
                tree = section.get("ros__parameters", {}) if isinstance(section, dict) else {}
                _flatten_into(tree, "", flat)
        return params_from_mapping(flat, source)

    def field(self, topic: str, name: str) -> npt.NDArray[Any]:
        try:
            return self.topics[topic][name]
        except KeyError:
            known = ", ".join(self.topics.get(topic, {})) or "none"
            raise KeyError(f"{self.path}: topic {topic} has no field {name!r} (fields: {known})") from None


def _flatten_into(tree: object, prefix: str, out: dict[str, object]) -> None:
    if isinstance(tree, dict):
        for key, value in tree.items():
            _flatten_into(value, f"{prefix}{key}." if isinstance(value, dict) else f"{prefix}{key}", out)
    elif prefix:
        out[prefix] = tree


# ----------------------------------------------------------------------------------------- files


def bag_files(path: str | os.PathLike[str]) -> tuple[Path, dict[str, Any], list[Path]]:
    """(bag dir, metadata map, MCAP files) of a bag directory, or of a single ``.mcap`` file."""
    p = Path(path)
    if p.is_file():
        return p.parent, {}, [p]
    if not p.is_dir():
        raise BagError(p, "no such bag (neither a bag directory nor an .mcap file)")
    meta_path = p / "metadata.yaml"
    if not meta_path.is_file():
        if (p / "summary.json").is_file() and not any(p.glob("*.mcap")):
            raise BagError(
                p, "a run_graph folder with no bag (run with --no-record?): only logs and summaries, nothing to analyse"
            )
        raise BagError(p, "no metadata.yaml: not a complete rosbag2 bag (a crashed recording? run bag_repair)")
    text = meta_path.read_text(encoding="utf-8")
    if text.startswith(PROVISIONAL_MARK):
        raise BagError(p, "metadata.yaml is provisional: the recording did not finish; run bag_repair on it")
    try:
        info = load_metadata_text(text, str(meta_path))
    except ValueError as exc:
        raise BagError(p, str(exc)) from None
    if info.get("storage_identifier") != "mcap":
        raise BagError(p, f"storage {info.get('storage_identifier')!r} is not supported (only mcap)")
    files = [p / Path(f).name for f in info.get("relative_file_paths") or []]
    missing = [str(f) for f in files if not f.is_file()]
    if not files or missing:
        raise BagError(p, f"bag files missing: {', '.join(missing) or 'none listed'}")
    return p, info, files


@dataclass
class _ChannelData:
    groups: list[tuple[U8Array, npt.NDArray[np.int64], int]] = field(default_factory=list)  # chunk, offsets, ordinal
    singles: list[tuple[int, bytes, int]] = field(default_factory=list)  # (log time, data, position) one by one


@dataclass
class _McapContent:
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    data: dict[int, _ChannelData] = field(default_factory=dict)
    complete: bool = True


def _read_mcap(buf: memoryview, source: Path, allow_incomplete: bool, verify_crc: bool = False) -> _McapContent:
    try:
        result = scan(buf)
    except McapFormatError as exc:
        raise BagError(source, str(exc)) from None
    if not result.has_footer and not allow_incomplete:
        raise BagError(source, "MCAP file has no footer (the recording was cut short); run bag_repair on the bag")
    out = _McapContent(complete=result.has_footer)
    pending: tuple[U8Array, memoryview] | None = None  # current chunk: (array, records), until its indexes end
    indexed = False
    ordinal = 0  # position in the file of the current chunk (or top-level message), for the file order

    def finish_chunk() -> None:
        if pending is not None and not indexed:
            _parse_chunk_slow(pending[1], out, ordinal)

    for opcode, start, end in result.records:
        content = buf[start:end]
        if opcode == OP_CHUNK:
            finish_chunk()
            chunk = parse_chunk(content)
            ordinal += 1
            try:
                records = chunk.decompressed()
            except McapFormatError as exc:
                raise BagError(source, str(exc)) from None
            if verify_crc and chunk.uncompressed_crc and zlib.crc32(records) != chunk.uncompressed_crc:
                raise BagError(source, f"chunk at byte {start - 9}: CRC mismatch (corrupt file)")
            arr = np.frombuffer(records, dtype=np.uint8)
            pending = (arr, memoryview(records))
            indexed = False
            # schemas / channels inside chunks (other writers) must be known before the indexes
            _collect_definitions(memoryview(records), out)
        elif opcode == OP_MESSAGE_INDEX and pending is not None:
            cid, pairs = parse_message_index(content)
            if len(pairs) == 0:
                continue
            if cid not in out.channels:
                raise BagError(source, f"message index of unknown channel {cid}")
            offsets = np.frombuffer(pairs, dtype="<u8").reshape(-1, 2)[:, 1].astype(np.int64)
            out.data.setdefault(cid, _ChannelData()).groups.append((pending[0], offsets, ordinal))
            indexed = True
        else:
            if opcode not in (OP_MESSAGE_INDEX,):
                finish_chunk()
                pending = None
            if opcode == OP_SCHEMA:
                s = parse_schema(content)
                out.schemas[s.id] = s
            elif opcode == OP_CHANNEL:
                c = parse_channel(content)
                out.channels[c.id] = c
            elif opcode == OP_METADATA:
                name, values = parse_metadata(content)
                out.metadata[name] = values
            elif opcode == OP_MESSAGE:
                ordinal += 1
                cid, _seq, log_time, _pub, data = parse_message(content)
                out.data.setdefault(cid, _ChannelData()).singles.append((log_time, bytes(data), ordinal << 32))
    finish_chunk()
    return out


def _collect_definitions(records: memoryview, out: _McapContent) -> None:
    """Schemas and channels stored inside a chunk (cheap check: only if the chunk starts with one)."""
    if len(records) == 0 or records[0] not in (OP_SCHEMA, OP_CHANNEL):
        return
    for opcode, start, end in iter_chunk_records(records):
        if opcode == OP_SCHEMA:
            s = parse_schema(records[start:end])
            out.schemas[s.id] = s
        elif opcode == OP_CHANNEL:
            c = parse_channel(records[start:end])
            out.channels[c.id] = c
        else:
            break


def _parse_chunk_slow(records: memoryview, out: _McapContent, ordinal: int) -> None:
    for opcode, start, end in iter_chunk_records(records):
        content = records[start:end]
        if opcode == OP_MESSAGE:
            cid, _seq, log_time, _pub, data = parse_message(content)
            out.data.setdefault(cid, _ChannelData()).singles.append((log_time, bytes(data), (ordinal << 32) | start))
        elif opcode == OP_SCHEMA:
            s = parse_schema(content)
            out.schemas[s.id] = s
        elif opcode == OP_CHANNEL:
            c = parse_channel(content)
            out.channels[c.id] = c


# ---------------------------------------------------------------------------------------- decode


def _gather(arr: U8Array, offsets: npt.NDArray[np.int64], at: int, width: int) -> U8Array:
    """Bytes [off+at, off+at+width) of every offset, as an (n, width) array (one fancy index)."""
    if width == 0:
        return np.empty((len(offsets), 0), dtype=np.uint8)
    n = arr.shape[0] - width + 1
    if n <= 0:
        raise ValueError("message record extends past its chunk")
    windows = as_strided(arr, shape=(n, width), strides=(arr.strides[0], arr.strides[0]), writeable=False)
    return np.ascontiguousarray(windows[offsets + at])


@dataclass
class _Frames:
    """The messages of one channel: log times, and their data as fixed-width rows or as blobs."""

    times: npt.NDArray[np.int64]
    frame: U8Array | None  # (n, width) if every message has the same length
    blobs: list[bytes] | None  # otherwise
    positions: npt.NDArray[np.int64]  # place in the file (chunk ordinal << 32 | offset): file order


def _channel_frames(cd: _ChannelData) -> _Frames:
    times: list[npt.NDArray[np.int64]] = []
    positions: list[npt.NDArray[np.int64]] = []
    frames: list[U8Array] = []
    blobs: list[bytes] = []
    uniform = True
    width: int | None = None
    for arr, offsets, ordinal in cd.groups:
        positions.append((np.int64(ordinal) << np.int64(32)) | offsets)
        # one gather of whole records, sized by the first message (the usual case: one layout per topic)
        first = int(offsets[0])
        record = 9 + int.from_bytes(arr[first + 1 : first + 9].tobytes(), "little")
        if uniform and int(offsets.max()) + record <= arr.shape[0] and record >= MESSAGE_DATA_OFFSET:
            block = _gather(arr, offsets, 0, record)
            lengths = block[:, 1:9].copy().view("<u8")[:, 0].astype(np.int64) - 22
            times.append(block[:, 15:23].copy().view("<u8")[:, 0].astype(np.int64))
        else:
            block = None
            lengths = _gather(arr, offsets, 1, 8).view("<u8")[:, 0].astype(np.int64) - 22
            times.append(_gather(arr, offsets, 15, 8).view("<u8")[:, 0].astype(np.int64))
        if uniform and (lengths == lengths[0]).all() and (width is None or width == int(lengths[0])):
            width = int(lengths[0])
            if block is not None:
                frames.append(block[:, MESSAGE_DATA_OFFSET:])
            else:
                frames.append(_gather(arr, offsets, MESSAGE_DATA_OFFSET, width))
        else:
            if uniform:
                blobs = [bytes(r) for f in frames for r in f]
                uniform = False
            for off, n in zip(offsets.tolist(), lengths.tolist(), strict=True):
                blobs.append(arr[off + MESSAGE_DATA_OFFSET : off + MESSAGE_DATA_OFFSET + n].tobytes())
    if cd.singles:
        times.append(np.array([t for t, _, _ in cd.singles], dtype=np.int64))
        positions.append(np.array([p for _, _, p in cd.singles], dtype=np.int64))
        if uniform and all(len(b) == (width if width is not None else len(cd.singles[0][1])) for _, b, _ in cd.singles):
            width = len(cd.singles[0][1])
            frames.append(np.frombuffer(b"".join(b for _, b, _ in cd.singles), dtype=np.uint8).reshape(-1, width))
        else:
            if uniform:
                blobs = [bytes(r) for f in frames for r in f]
                uniform = False
            blobs.extend(b for _, b, _ in cd.singles)
    t = np.concatenate(times) if times else np.empty(0, dtype=np.int64)
    pos = np.concatenate(positions) if positions else np.empty(0, dtype=np.int64)
    order = None
    if pos.size > 1 and (np.diff(pos) < 0).any():  # file order first (singles were appended last)
        order = np.argsort(pos, kind="stable")
    if t.size > 1 and (np.diff(t if order is None else t[order]) < 0).any():  # then log-time order
        order = np.lexsort((pos, t))
    if order is not None:
        t = t[order]
        pos = pos[order]
    if uniform:
        frame = np.concatenate(frames) if frames else np.empty((0, width or 0), dtype=np.uint8)
        return _Frames(t, frame[order] if order is not None else frame, None, pos)
    if order is not None:
        blobs = [blobs[i] for i in order.tolist()]
    return _Frames(t, None, blobs, pos)


def _decode_float64_multi_array(topic: str, fr: _Frames) -> tuple[TopicLayout, npt.NDArray[np.float64]]:
    if fr.frame is not None and len(fr.frame):
        label, _ = decode_float64_multi_array(fr.frame[0].tobytes())
        layout = layout_for_label(topic, label)
        prefix = np.frombuffer(layout.cdr_prefix, dtype=np.uint8)
        mask = layout.cdr_prefix_mask
        width = prefix.size + 8 * layout.size
        if fr.frame.shape[1] == width and (fr.frame[:, : prefix.size][:, mask] == prefix[mask]).all():
            data = np.ascontiguousarray(fr.frame[:, prefix.size :]).view("<f8")
            return layout, data.astype(np.float64, copy=False).reshape(-1, layout.size)
    blobs = fr.blobs if fr.blobs is not None else [r.tobytes() for r in (fr.frame if fr.frame is not None else [])]
    if not blobs:
        layout = LAYOUTS.get(topic, TopicLayout(topic, ("t", "k"), "empty topic of unknown layout"))
        return layout, np.empty((0, layout.size))
    label0, _first = decode_float64_multi_array(blobs[0])
    layout = layout_for_label(topic, label0)
    rows = np.empty((len(blobs), layout.size), dtype=np.float64)
    for i, blob in enumerate(blobs):
        label, data = decode_float64_multi_array(blob)
        if label != label0 or data.shape != (layout.size,):
            raise ValueError(f"{topic}: message {i} has layout '{label}' ({data.size} values), expected '{label0}'")
        rows[i] = data
    return layout, rows


def _decode_clock(fr: _Frames) -> dict[str, npt.NDArray[Any]]:
    if fr.frame is not None and (fr.frame.shape[1] >= 12 or len(fr.frame) == 0):
        f = fr.frame
        sec = np.ascontiguousarray(f[:, 4:8]).view("<i4")[:, 0] if len(f) else np.empty(0, np.int32)
        nsec = np.ascontiguousarray(f[:, 8:12]).view("<u4")[:, 0] if len(f) else np.empty(0, np.uint32)
    else:
        blobs = fr.blobs or []
        sec = np.array([int.from_bytes(b[4:8], "little", signed=True) for b in blobs], dtype=np.int32)
        nsec = np.array([int.from_bytes(b[8:12], "little") for b in blobs], dtype=np.uint32)
    return {"t": sec.astype(np.float64) + nsec.astype(np.float64) * 1e-9, "sec": sec, "nanosec": nsec}


def _decode_strings(fr: _Frames) -> npt.NDArray[np.object_]:
    """``std_msgs/msg/String`` (e.g. ``/halfcar/status`` events): CDR header, uint32 length, text, NUL."""
    blobs = fr.blobs if fr.blobs is not None else [r.tobytes() for r in (fr.frame if fr.frame is not None else [])]
    out = np.empty(len(blobs), dtype=object)
    for i, b in enumerate(blobs):
        if len(b) < 8:
            raise ValueError(f"std_msgs/msg/String message {i} is truncated")
        n = int.from_bytes(b[4:8], "little")
        out[i] = b[8 : 8 + max(n - 1, 0)].decode("utf-8", errors="replace")
    return out


# ------------------------------------------------------------------------------------------ API


def load_bag(
    path: str | os.PathLike[str],
    topics: list[str] | None = None,
    allow_incomplete: bool = False,
    verify_crc: bool = True,
) -> Bag:
    """Load a bag directory (or one ``.mcap`` file) into numpy arrays per topic and field.

    ``topics`` restricts decoding to those topics.  A bag whose recording was cut short raises
    :class:`BagError` (run ``bag_repair``) unless ``allow_incomplete`` (then only the complete
    chunks are read; the metadata may be provisional).  ``verify_crc`` (default on, as in the
    ``mcap`` reader and rosbags) checks every chunk's CRC: a corrupt chunk is a :class:`BagError`,
    never numbers read from damaged bytes.
    """
    try:
        bag_dir, info, files = bag_files(path)
    except BagError:
        if not allow_incomplete:
            raise
        p = Path(path)
        bag_dir, info, files = p, {}, sorted(p.glob("*.mcap"))
        if not files:
            raise
    custom = dict(info.get("custom_data") or {})
    bag = Bag(bag_dir, info, custom)
    for file in files:
        with open(file, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            if size == 0:
                raise BagError(file, "empty MCAP file")
            mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        try:
            _load_file(bag, memoryview(mm), file, topics, allow_incomplete, verify_crc)
        except (IndexError, struct.error, UnicodeDecodeError, McapFormatError) as exc:
            raise BagError(file, f"corrupt MCAP file ({type(exc).__name__}: {exc})") from None
        finally:
            try:
                mm.close()
            except BufferError:  # arrays still refer to it: leave it to the garbage collector
                pass
    return bag


def _load_file(
    bag: Bag, buf: memoryview, file: Path, wanted: list[str] | None, allow_incomplete: bool, verify_crc: bool
) -> None:
    content = _read_mcap(buf, file, allow_incomplete, verify_crc)
    if not bag.custom_data and MCAP_CUSTOM_DATA_RECORD in content.metadata:
        bag.custom_data = dict(content.metadata[MCAP_CUSTOM_DATA_RECORD])
    for cid, ch in content.channels.items():
        schema = content.schemas.get(ch.schema_id)
        msgtype = schema.name if schema is not None else ""
        topic = ch.topic
        if wanted is not None and topic not in wanted:
            continue
        bag.msgtypes[topic] = msgtype
        bag.qos_text[topic] = ch.metadata.get("offered_qos_profiles", "")
        if topic in bag.timestamps:
            raise BagError(file, f"topic {topic} appears on two channels or files (not supported)")
        if ch.message_encoding != "cdr":
            bag.skipped[topic] = f"message encoding {ch.message_encoding!r} is not cdr"
            continue
        fr = _channel_frames(content.data.get(cid, _ChannelData()))
        bag.timestamps[topic] = fr.times
        try:
            if msgtype == FLOAT64_MULTI_ARRAY:
                layout, rows = _decode_float64_multi_array(topic, fr)
                bag.layouts[topic] = layout
                bag.rows[topic] = rows
                bag.topics[topic] = {name: rows[:, i] for i, name in enumerate(layout.fields)}
            elif msgtype == CLOCK_TYPE:
                bag.topics[topic] = _decode_clock(fr)
            elif msgtype == STRING_TYPE:
                bag.topics[topic] = {"data": _decode_strings(fr)}
            else:
                bag.skipped[topic] = f"type {msgtype} is not decoded by this loader"
        except ValueError as exc:
            raise BagError(file, str(exc)) from None


def _checked_records(chunk: Any, source: Path, start: int) -> bytes:
    """A chunk's decompressed records, after its CRC (if it has one) was checked."""
    try:
        records: bytes = chunk.decompressed()
    except McapFormatError as exc:
        raise BagError(source, str(exc)) from None
    if chunk.uncompressed_crc and zlib.crc32(records) != chunk.uncompressed_crc:
        raise BagError(source, f"chunk at byte {start - 9}: CRC mismatch (corrupt file)")
    return records


def verify_bag(path: str | os.PathLike[str]) -> int:
    """Check that every MCAP file of a bag is complete and every chunk's CRC matches; the number of
    chunks checked.  :class:`BagError` (one line) otherwise: for a player, before it publishes anything."""
    _bag_dir, _info, files = bag_files(path)
    checked = 0
    for file in files:
        with open(file, "rb") as f:
            if os.fstat(f.fileno()).st_size == 0:
                raise BagError(file, "empty MCAP file")
            mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        try:
            buf = memoryview(mm)
            result = _scan_complete(buf, file)
            for opcode, start, end in result.records:
                if opcode == OP_CHUNK:
                    try:
                        chunk = parse_chunk(buf[start:end])
                    except (IndexError, struct.error, UnicodeDecodeError, McapFormatError) as exc:
                        raise BagError(file, f"corrupt MCAP file ({type(exc).__name__}: {exc})") from None
                    _checked_records(chunk, file, start)
                    checked += 1
            del buf
        finally:
            try:
                mm.close()
            except BufferError:
                pass
    return checked


def iter_raw_messages(
    path: str | os.PathLike[str], topics: Sequence[str] | None = None
) -> Iterator[tuple[str, int, bytes]]:
    """(topic, log time [ns], CDR bytes) of every message of a complete bag, in log-time order.

    Messages with equal log times keep their order in the file (the order they were written).
    Streams chunk by chunk (memory: the chunks whose time ranges overlap, one chunk for bags
    written by :class:`BagWriter`), for a player: the bytes go straight to an rclpy publisher of
    the serialized message.  ``topics`` restricts the output to those topics.
    """
    _bag_dir, _info, files = bag_files(path)
    wanted = set(topics) if topics is not None else None
    for file in files:
        with open(file, "rb") as f:
            mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        try:
            yield from _stream_file(memoryview(mm), file, wanted)
        finally:
            try:
                mm.close()
            except BufferError:
                pass


def _scan_complete(buf: memoryview, file: Path) -> Any:
    """The records of a finished MCAP file; :class:`BagError` if it is malformed or cut short."""
    try:
        result = scan(buf)
    except McapFormatError as exc:
        raise BagError(file, str(exc)) from None
    if not result.has_footer:
        raise BagError(file, "MCAP file has no footer (the recording was cut short); run bag_repair on the bag")
    return result


def _stream_file(buf: memoryview, file: Path, wanted: set[str] | None) -> Iterator[tuple[str, int, bytes]]:
    result = _scan_complete(buf, file)
    topic_of: dict[int, str] = {}
    pending: list[tuple[int, int, str, bytes]] = []  # (log time, position, topic, data)
    pending_end = -1

    def take(records: memoryview, ordinal: int) -> list[tuple[int, int, str, bytes]]:
        out = []
        for opcode, start, end in iter_chunk_records(records):
            if opcode == OP_MESSAGE:
                cid, _seq, log_time, _pub, data = parse_message(records[start:end])
                topic = topic_of.get(cid)
                if topic is not None and (wanted is None or topic in wanted):
                    out.append((log_time, (ordinal << 32) | start, topic, bytes(data)))
            elif opcode == OP_CHANNEL:
                c = parse_channel(records[start:end])
                topic_of[c.id] = c.topic
        return out

    ordinal = 0
    for opcode, start, end in result.records:
        content = buf[start:end]
        if opcode == OP_CHANNEL:
            c = parse_channel(content)
            topic_of[c.id] = c.topic
            continue
        if opcode == OP_CHUNK:
            chunk = parse_chunk(content)
            first = chunk.start_time
            ordinal += 1
            batch = take(memoryview(_checked_records(chunk, file, start)), ordinal)
        elif opcode == OP_MESSAGE:
            ordinal += 1
            batch = take(buf[start - 9 : end], ordinal)
            first = batch[0][0] if batch else pending_end
        else:
            continue
        if pending and first >= pending_end:  # nothing later can precede what is pending
            pending.sort(key=lambda e: (e[0], e[1]))
            for t, _p, topic, data in pending:
                yield topic, t, data
            pending = []
        pending.extend(batch)
        if batch:
            pending_end = max(pending_end, max(e[0] for e in batch))
    pending.sort(key=lambda e: (e[0], e[1]))
    for t, _p, topic, data in pending:
        yield topic, t, data
