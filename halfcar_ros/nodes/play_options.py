"""What ``bag_player`` plays and how: its parameters read and checked, and checked against the bag.

:func:`read_play_options` reads the player's own parameters (:data:`~halfcar_ros.nodes.local_params.PLAYER_PARAMS`,
already range-checked when declared) and its ``topics`` filter; :func:`select_topics` checks them
against the bag's index and names the topics to play.  A bad value is a
:class:`~halfcar_ros.core.params.ParamError` naming the parameter, before anything is published.
No rclpy here.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from halfcar_ros.bag.index import BagIndex
from halfcar_ros.core.params import ParamError, ParamValue

TOPICS_DESCRIPTION = "topics to play: a string array [/a,/b] or a comma-separated string; empty: every topic of the bag"


def check_topics(value: object, source: str) -> list[str]:
    """The ``topics`` filter as a list (``[]``: every topic); :class:`ParamError` if it is not topic names."""
    if value is None:  # rclpy's value of an empty array (-p topics:=[])
        items = []
    elif isinstance(value, str):
        items = [t.strip() for t in value.split(",") if t.strip()]
    elif isinstance(value, (list, tuple)) and all(isinstance(t, str) for t in value):
        items = [t.strip() for t in value if t.strip()]
    else:
        raise ParamError(source, "topics", f"got {value!r}; allowed: {TOPICS_DESCRIPTION}")
    bad = [t for t in items if not t.startswith("/")]
    if bad:
        raise ParamError(source, "topics", f"got {bad[0]!r}; allowed: absolute topic names (starting with '/')")
    return list(dict.fromkeys(items))


@dataclass(frozen=True)
class PlayOptions:
    """The player's parameters (doc/recording-and-analysis.md, "Play back")."""

    bag: str  # a rosbag2 directory or an .mcap file
    filter: list[str]  # the topics to play ([]: every topic of the bag)
    rate: float  # speed factor; 0: as fast as possible
    start_offset: float  # [s] after the bag's start
    clock: bool  # publish /clock at the rows' sim time
    loop: bool
    wait_for_subscribers: int  # per played topic, before playing
    wait_timeout: float  # [s]
    ack_timeout: float  # [s] for the readers' acknowledgements at the end
    reliability: str  # "recorded" or an override
    durability: str  # "recorded" or an override
    qos_depth: int  # 0: as recorded


def read_play_options(local: Mapping[str, ParamValue], topics: object, source: str) -> PlayOptions:
    """The options from the player's own parameters ``local`` and its ``topics`` value; ``bag`` is required."""
    selected = check_topics(topics, source)
    bag = str(local.get("bag") or "")
    if not bag:
        raise ParamError(source, "bag", "is required: -p bag:=DIR (a rosbag2 directory or an .mcap file)")
    return PlayOptions(
        bag=bag,
        filter=selected,
        rate=float(local.get("rate", 1.0)),
        start_offset=float(local.get("start_offset", 0.0)),
        clock=bool(local.get("clock", False)),
        loop=bool(local.get("loop", False)),
        wait_for_subscribers=int(local.get("wait_for_subscribers", 0)),
        wait_timeout=float(local.get("wait_timeout", 30.0)),
        ack_timeout=float(local.get("ack_timeout", 5.0)),
        reliability=str(local.get("reliability") or "recorded"),
        durability=str(local.get("durability") or "recorded"),
        qos_depth=int(local.get("qos_depth", 0)),
    )


def select_topics(options: PlayOptions, index: BagIndex, source: str) -> list[str]:
    """The topics to play (the filter's, else every topic of the bag); :class:`ParamError` for a topic the
    bag does not have or a ``start_offset`` beyond its end."""
    known = index.topics
    unknown = [t for t in options.filter if t not in known]
    if unknown:
        raise ParamError(
            source,
            "topics",
            f"got {unknown[0]!r}, not a topic of {index.path}; its topics: {', '.join(known) or 'none'}",
        )
    if options.start_offset > 0 and options.start_offset > index.duration_s:
        raise ParamError(
            source,
            "start_offset",
            f"got {options.start_offset:g} s; the bag {index.path} lasts {index.duration_s:g} s",
        )
    return options.filter or list(known)
