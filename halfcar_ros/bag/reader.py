"""Fast loading of rosbag2 MCAP bags into numpy: every message of a topic decoded at once.

``load_bag(path)`` returns a :class:`Bag` with, per topic, ``{field: 1-D float64 array}`` keyed by
the field names of the layout label the messages carry (``layout.dim[0].label``), so a bag is read
without knowing the layouts in advance.  ``/clock`` becomes ``{"t", "sec", "nanosec"}`` and
``std_msgs/msg/String`` topics ``{"data": object array of str}``.

It is fast because it never decodes one message at a time: the MCAP file is memory-mapped, its
message indexes locate every message (:mod:`~halfcar_ros.bag.mcap_content`), numpy gathers the
messages of a channel in one indexing operation (:mod:`~halfcar_ros.bag.frames`) and decodes them
as columns (:mod:`~halfcar_ros.bag.decode`).
"""

from __future__ import annotations

import functools
import mmap
import os
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from halfcar_ros.bag.bag_files import bag_files
from halfcar_ros.bag.decode import clock_columns, float64_rows, string_column
from halfcar_ros.bag.frames import channel_frames
from halfcar_ros.bag.mcap_content import ChannelData, read_mcap
from halfcar_ros.bag.mcap_records import McapFormatError
from halfcar_ros.bag.metadata import KEY_PARAMS, MCAP_CUSTOM_DATA_RECORD, QosProfile, parse_qos, yaml_load
from halfcar_ros.bag.writer import BagError
from halfcar_ros.core.params import Params, params_from_mapping
from halfcar_ros.topics import CLOCK_TYPE, FLOAT64_MULTI_ARRAY, STRING_TYPE, TopicLayout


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
    #: publish time [ns]: the publisher's clock when it wrote the message (a live recording), else the log time
    publish_times: dict[str, npt.NDArray[np.int64]] = field(default_factory=dict)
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
    content = read_mcap(buf, file, allow_incomplete, verify_crc)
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
        fr = channel_frames(content.data.get(cid, ChannelData()))
        bag.timestamps[topic] = fr.times
        bag.publish_times[topic] = fr.publish_times
        try:
            if msgtype == FLOAT64_MULTI_ARRAY:
                layout, rows = float64_rows(topic, fr)
                bag.layouts[topic] = layout
                bag.rows[topic] = rows
                bag.topics[topic] = {name: rows[:, i] for i, name in enumerate(layout.fields)}
            elif msgtype == CLOCK_TYPE:
                bag.topics[topic] = clock_columns(fr)
            elif msgtype == STRING_TYPE:
                bag.topics[topic] = {"data": string_column(fr)}
            else:
                bag.skipped[topic] = f"type {msgtype} is not decoded by this loader"
        except ValueError as exc:
            raise BagError(file, str(exc)) from None
