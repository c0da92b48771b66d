"""rosbag2 ``metadata.yaml`` (version 9), offered QoS profiles, message types and their hashes.

Written as rosbag2's Jazzy branch writes it (``rosbag2_storage/yaml.hpp``, ``qos.cpp``) and as
``rosbags.rosbag2.metadata`` reads it: version 9 has ``offered_qos_profiles`` as a list of maps
with rmw's lower-case policy names, durations as ``{sec, nsec}`` and the RIHS01
``type_description_hash`` of each type.  The format, field by field, is in
doc/recording-and-analysis.md.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import yaml

from halfcar_ros.topics import CLOCK_MSGDEF, CLOCK_TYPE, FLOAT64_MULTI_ARRAY, FLOAT64_MULTI_ARRAY_MSGDEF

METADATA_VERSION = 9
STORAGE_ID = "mcap"
ROS_DISTRO = "jazzy"
MCAP_PROFILE = "ros2"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
#: The first line of a ``metadata.yaml`` written while the recording was still running.
PROVISIONAL_MARK = "# PROVISIONAL"

#: RIHS01 type description hashes of the Jazzy interface packages (``share/*/msg/*.json``).
TYPE_HASHES: dict[str, str] = {
    FLOAT64_MULTI_ARRAY: "RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f",
    CLOCK_TYPE: "RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564",
}

#: ros2msg schema texts of the types this package records.
MESSAGE_DEFINITIONS: dict[str, str] = {
    FLOAT64_MULTI_ARRAY: FLOAT64_MULTI_ARRAY_MSGDEF,
    CLOCK_TYPE: CLOCK_MSGDEF,
}

#: Keys of ``custom_data`` written by this package (see :func:`run_custom_data`).
KEY_VERSION = "halfcar_ros.version"
KEY_PARAMS = "halfcar_ros.params"
KEY_CONTROLLER = "halfcar_ros.controller"
KEY_MODE = "halfcar_ros.mode"
KEY_ROAD = "halfcar_ros.road"
#: JSON list of the nodes the recorder saw publishing /halfcar/command, ``[{"node", "namespace"}]``
#: (the run's controller, whoever it was; absent from bags of older versions and offline bags)
KEY_COMMAND_PUBLISHERS = "halfcar_ros.command_publishers"

#: Name of the MCAP Metadata record that carries ``custom_data`` from the start of a recording
#: (so that ``bag_repair`` can restore it even when ``metadata.yaml`` is lost).
MCAP_CUSTOM_DATA_RECORD = "halfcar_ros.custom_data"
#: rosbag2's own MCAP Metadata record (written at close: the serialized ``metadata.yaml``).
MCAP_ROSBAG2_RECORD = "rosbag2"

_Loader: Any = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
_Dumper: Any = getattr(yaml, "CSafeDumper", yaml.SafeDumper)


def yaml_load(text: str) -> Any:
    """``yaml.safe_load`` through libyaml when available (ten times faster)."""
    return yaml.load(text, Loader=_Loader)


def yaml_dump(doc: Any) -> str:
    return str(yaml.dump(doc, Dumper=_Dumper, sort_keys=False, allow_unicode=True, width=1 << 16))


INFINITE_SEC = 9223372036
INFINITE_NSEC = 854775807

_HISTORY = ("system_default", "keep_last", "keep_all", "unknown")
_RELIABILITY = ("system_default", "reliable", "best_effort", "unknown", "best_available")
_DURABILITY = ("system_default", "transient_local", "volatile", "unknown", "best_available")
_LIVELINESS = ("system_default", "automatic", "manual_by_node", "manual_by_topic", "unknown", "best_available")


@dataclass(frozen=True)
class Duration:
    sec: int = INFINITE_SEC
    nsec: int = INFINITE_NSEC


@dataclass(frozen=True)
class QosProfile:
    """One offered QoS profile, with rosbag2 version-9 policy names.

    The default is rclpy's default publisher profile as a DDS endpoint reports it: keep last 10,
    reliable, volatile, automatic liveliness, infinite deadline / lifespan / lease.
    """

    history: str = "keep_last"
    depth: int = 10
    reliability: str = "reliable"
    durability: str = "volatile"
    deadline: Duration = Duration()
    lifespan: Duration = Duration()
    liveliness: str = "automatic"
    liveliness_lease_duration: Duration = Duration()
    avoid_ros_namespace_conventions: bool = False

    def __post_init__(self) -> None:
        for name, allowed in (
            ("history", _HISTORY),
            ("reliability", _RELIABILITY),
            ("durability", _DURABILITY),
            ("liveliness", _LIVELINESS),
        ):
            if getattr(self, name) not in allowed:
                raise ValueError(f"QoS {name} {getattr(self, name)!r}; allowed: {', '.join(allowed)}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, item: Mapping[str, Any]) -> QosProfile:
        """From a version-9 map, or a version 4-8 map with integer enums."""

        def policy(key: str, names: tuple[str, ...], default: str) -> str:
            value = item.get(key, default)
            if isinstance(value, int) and not isinstance(value, bool):
                return names[value] if 0 <= value < len(names) else "unknown"
            return str(value).lower()

        def duration(key: str) -> Duration:
            d = item.get(key) or {}
            return Duration(int(d.get("sec", INFINITE_SEC)), int(d.get("nsec", INFINITE_NSEC)))

        return cls(
            history=policy("history", _HISTORY, "keep_last"),
            depth=int(item.get("depth", 10)),
            reliability=policy("reliability", _RELIABILITY, "reliable"),
            durability=policy("durability", _DURABILITY, "volatile"),
            deadline=duration("deadline"),
            lifespan=duration("lifespan"),
            liveliness=policy("liveliness", _LIVELINESS, "automatic"),
            liveliness_lease_duration=duration("liveliness_lease_duration"),
            avoid_ros_namespace_conventions=bool(item.get("avoid_ros_namespace_conventions", False)),
        )


DEFAULT_QOS = QosProfile()
#: ``/clock`` as rclpy's TimeSource and rosbag2's player offer it (keep last 1, reliable).
CLOCK_QOS = QosProfile(depth=1)


def qos_list_to_yaml(profiles: Sequence[QosProfile]) -> str:
    """The MCAP channel metadata string: a YAML list of version-9 maps (empty string for none)."""
    if not profiles:
        return ""
    return yaml_dump([p.to_dict() for p in profiles]).strip()


def parse_qos(value: object) -> list[QosProfile]:
    """Offered QoS profiles from a metadata.yaml entry or MCAP channel metadata (list or YAML string)."""
    if value is None or value == "":
        return []
    items = yaml_load(value) if isinstance(value, str) else value
    if not isinstance(items, list):
        raise ValueError(f"offered_qos_profiles is not a list: {value!r}")
    return [QosProfile.from_dict(item) for item in items]


@dataclass(frozen=True)
class TopicInfo:
    """A topic of a bag: name, type, QoS, type hash and how many messages it holds."""

    name: str
    msgtype: str
    offered_qos_profiles: tuple[QosProfile, ...] = (DEFAULT_QOS,)
    type_description_hash: str = ""
    serialization_format: str = MESSAGE_ENCODING
    message_count: int = 0


def build_metadata(
    topics: Sequence[TopicInfo],
    relative_file: str,
    start_ns: int,
    end_ns: int,
    message_count: int,
    custom_data: Mapping[str, str] | None,
) -> dict[str, Any]:
    """The ``metadata.yaml`` document (version 9) of a one-file MCAP bag."""
    duration = max(0, end_ns - start_ns) if message_count else 0
    start = start_ns if message_count else 0
    return {
        "rosbag2_bagfile_information": {
            "version": METADATA_VERSION,
            "storage_identifier": STORAGE_ID,
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": message_count,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": t.name,
                        "type": t.msgtype,
                        "serialization_format": t.serialization_format,
                        "offered_qos_profiles": [p.to_dict() for p in t.offered_qos_profiles],
                        "type_description_hash": t.type_description_hash,
                    },
                    "message_count": t.message_count,
                }
                for t in topics
            ],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [relative_file],
            "files": [
                {
                    "path": relative_file,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": {"nanoseconds": duration},
                    "message_count": message_count,
                }
            ],
            "custom_data": dict(custom_data) if custom_data else None,
            "ros_distro": ROS_DISTRO,
        }
    }


def dump_metadata(doc: Mapping[str, Any]) -> str:
    return yaml_dump(dict(doc))


def load_metadata_text(text: str, source: str) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` map of a metadata.yaml text (ValueError if it is not one)."""
    try:
        doc = yaml_load(text)
    except yaml.YAMLError as exc:
        raise ValueError(f"{source}: not valid YAML ({' '.join(str(exc).split())})") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("rosbag2_bagfile_information"), dict):
        raise ValueError(f"{source}: no rosbag2_bagfile_information section")
    info: dict[str, Any] = doc["rosbag2_bagfile_information"]
    return info


def topics_from_metadata(info: Mapping[str, Any]) -> list[TopicInfo]:
    out = []
    for entry in info.get("topics_with_message_count") or []:
        tm = entry["topic_metadata"]
        out.append(
            TopicInfo(
                name=tm["name"],
                msgtype=tm["type"],
                offered_qos_profiles=tuple(parse_qos(tm.get("offered_qos_profiles"))),
                type_description_hash=tm.get("type_description_hash", "") or "",
                serialization_format=tm.get("serialization_format", MESSAGE_ENCODING),
                message_count=int(entry.get("message_count", 0)),
            )
        )
    return out


def publishers_text(publishers: Sequence[Mapping[str, str]]) -> str:
    """The ``KEY_COMMAND_PUBLISHERS`` value: ``[{"node": name, "namespace": ns}, ...]`` as JSON."""
    return json.dumps([{"node": str(p["node"]), "namespace": str(p.get("namespace", "/"))} for p in publishers])


def parse_publishers(text: str | None) -> list[dict[str, str]] | None:
    """The nodes of a ``KEY_COMMAND_PUBLISHERS`` value; None where the bag has none (or it is not such a list)."""
    if text is None:
        return None
    try:
        items = json.loads(text)
    except ValueError:
        return None
    if not isinstance(items, list) or not all(isinstance(i, dict) and isinstance(i.get("node"), str) for i in items):
        return None
    return [{"node": i["node"], "namespace": str(i.get("namespace") or "/")} for i in items]


def run_custom_data(
    params_yaml: str | None = None,
    controller: str | None = None,
    mode: str | None = None,
    road: str | None = None,
    extra: Mapping[str, str] | None = None,
) -> dict[str, str]:
    """``custom_data`` of a run: package version, parameters (params-file YAML), controller, mode, road."""
    from halfcar_ros import __version__

    data = {KEY_VERSION: __version__}
    if params_yaml is not None:
        data[KEY_PARAMS] = params_yaml
    if controller is not None:
        data[KEY_CONTROLLER] = controller
    if mode is not None:
        data[KEY_MODE] = mode
    if road is not None:
        data[KEY_ROAD] = road
    if extra:
        data.update({str(k): str(v) for k, v in extra.items()})
    return data
