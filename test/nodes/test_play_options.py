"""bag_player's options: the topics filter, the required bag, and the checks against the bag's index."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from halfcar_ros.bag.index import index_bag
from halfcar_ros.bag.writer import BagWriter
from halfcar_ros.core.params import ParamError
from halfcar_ros.nodes.local_params import PLAYER_PARAMS
from halfcar_ros.nodes.play_options import check_topics, read_play_options, select_topics
from halfcar_ros.topics import COMMAND, FLOAT64_MULTI_ARRAY, STATE

DEFAULTS = {spec.name: spec.default for spec in PLAYER_PARAMS}


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two topics over 0.5 s of log time."""
    path = tmp_path_factory.mktemp("play") / "b"
    with BagWriter(path) as writer:
        for layout in (STATE, COMMAND):
            writer.add_topic(layout.name, FLOAT64_MULTI_ARRAY)
        for k in range(6):
            writer.write(STATE.name, k * 100_000_000, STATE.encode(np.zeros(STATE.size)))
            writer.write(COMMAND.name, k * 100_000_000, COMMAND.encode(np.zeros(COMMAND.size)))
    return path


@pytest.mark.parametrize(
    ("value", "expected"),
    [(None, []), ("", []), ("/a, /b,/a", ["/a", "/b"]), (["/b", " /a "], ["/b", "/a"]), (("/x",), ["/x"])],
)
def test_check_topics_accepts_arrays_and_comma_separated_names(value: object, expected: list[str]) -> None:
    assert check_topics(value, "src") == expected


@pytest.mark.parametrize(("value", "message"), [(3, "got 3; allowed: topics to play"), ("/a,b", "got 'b'; allowed")])
def test_check_topics_names_the_parameter_and_what_is_allowed(value: object, message: str) -> None:
    with pytest.raises(ParamError, match=message) as err:
        check_topics(value, "src")
    assert (err.value.source, err.value.param) == ("src", "topics")


def test_the_defaults_and_a_required_bag(bag: Path) -> None:
    with pytest.raises(ParamError, match="is required: -p bag:=DIR") as err:
        read_play_options(DEFAULTS, "", "src")
    assert err.value.param == "bag"
    opts = read_play_options({**DEFAULTS, "bag": str(bag), "rate": 0.0}, [STATE.name], "src")
    assert (opts.bag, opts.filter, opts.rate, opts.start_offset, opts.loop) == (str(bag), [STATE.name], 0.0, 0.0, False)
    assert (opts.reliability, opts.durability, opts.qos_depth) == ("recorded", "recorded", 0)


def test_select_topics_checks_the_filter_and_the_offset_against_the_bag(bag: Path) -> None:
    index = index_bag(str(bag))
    every = read_play_options({**DEFAULTS, "bag": str(bag)}, "", "src")
    assert select_topics(every, index, "src") == list(index.topics) == [STATE.name, COMMAND.name]
    one = read_play_options({**DEFAULTS, "bag": str(bag), "start_offset": 0.5}, COMMAND.name, "src")
    assert select_topics(one, index, "src") == [COMMAND.name]
    unknown = read_play_options({**DEFAULTS, "bag": str(bag)}, "/nope", "src")
    with pytest.raises(ParamError, match=rf"got '/nope', not a topic of .*; its topics: {STATE.name}, {COMMAND.name}"):
        select_topics(unknown, index, "src")
    late = read_play_options({**DEFAULTS, "bag": str(bag), "start_offset": 0.6}, "", "src")
    with pytest.raises(ParamError, match=r"got 0.6 s; the bag .* lasts 0.5 s") as err:
        select_topics(late, index, "src")
    assert err.value.param == "start_offset"
