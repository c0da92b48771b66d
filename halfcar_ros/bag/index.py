"""What a player needs to know of a bag before playing it: topics, types, offered QoS, time span; a row's sim time."""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

from halfcar_ros.bag.bag_files import bag_files
from halfcar_ros.bag.metadata import QosProfile, parse_qos, topics_from_metadata
from halfcar_ros.bag.reader import load_bag
from halfcar_ros.topics import LAYOUTS, decode_float64_multi_array


@dataclass
class BagTopic:
    name: str
    msgtype: str
    qos: list[QosProfile]
    count: int


@dataclass
class BagIndex:
    """What the player needs to know of a bag before playing it: topics, types, QoS, time span [ns]."""

    path: Path
    topics: dict[str, BagTopic]
    start_ns: int
    end_ns: int

    @property
    def duration_s(self) -> float:
        return max(0, self.end_ns - self.start_ns) * 1e-9


def index_bag(path: str) -> BagIndex:
    """Topics, types, QoS and time span from ``metadata.yaml`` (or from the MCAP file of a bare ``.mcap``)."""
    bag_dir, info, _files = bag_files(path)
    if info:
        topics = {
            t.name: BagTopic(t.name, t.msgtype, list(t.offered_qos_profiles), t.message_count)
            for t in topics_from_metadata(info)
        }
        start = int((info.get("starting_time") or {}).get("nanoseconds_since_epoch", 0))
        duration = int((info.get("duration") or {}).get("nanoseconds", 0))
        return BagIndex(bag_dir, topics, start, start + duration)
    bag = load_bag(path)  # a bare .mcap file: the channels tell types and QoS
    topics = {}
    for name, msgtype in bag.msgtypes.items():
        try:
            qos = parse_qos(bag.qos_text.get(name, ""))
        except ValueError:
            qos = []
        stamps = bag.timestamps.get(name)
        topics[name] = BagTopic(name, msgtype, qos, 0 if stamps is None else len(stamps))
    stamps_all = [int(s[0]) for s in bag.timestamps.values() if len(s)] + [
        int(s[-1]) for s in bag.timestamps.values() if len(s)
    ]
    start = min(stamps_all) if stamps_all else 0
    end = max(stamps_all) if stamps_all else 0
    return BagIndex(Path(path), topics, start, end)


def sim_time_of(topic: str, blob: bytes) -> float | None:
    """Element 0 (``t``) of a serialized Float64MultiArray message, None if it has no data."""
    layout = LAYOUTS.get(topic)
    if layout is not None and len(blob) == len(layout.cdr_prefix) + 8 * layout.size:
        return float(struct.unpack_from("<d", blob, len(layout.cdr_prefix))[0])
    try:
        _label, data = decode_float64_multi_array(bytes(blob))
    except (ValueError, IndexError, struct.error, UnicodeDecodeError):
        return None
    return float(data[0]) if data.size else None
