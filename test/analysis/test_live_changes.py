"""Live parameter changes of a recorded run: read from /halfcar/status, in the run's notes, marked in figures."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import matplotlib.pyplot as plt

from halfcar_ros.analysis.live_changes import change_note, mark_changes, parameter_changes
from halfcar_ros.analysis.runs import load_run
from halfcar_ros.bag.metadata import run_custom_data
from halfcar_ros.bag.writer import BagWriter
from halfcar_ros.core.params import defaults, dump_params_yaml
from halfcar_ros.core.simulation import simulate
from halfcar_ros.nodes.reports import PARAMETER_CHANGED, event_text
from halfcar_ros.topics import LAYOUTS, STATUS_TOPIC, STRING_TYPE

CHANGE = {"name": "controller.k_1", "old": 10.0, "new": 12.0, "t": 2.0, "k": 2000}


def _string_cdr(text: str) -> bytes:
    data = text.encode("utf-8") + b"\x00"
    return b"\x00\x01\x00\x00" + struct.pack("<I", len(data)) + data


def test_only_well_formed_change_events_count_in_time_order() -> None:
    texts = [
        event_text("controller", PARAMETER_CHANGED, {**CHANGE, "t": 3.0, "name": "controller.T_r"}),
        event_text("plant_simulator", "progress", {"t": 1.0}),
        "not json",
        json.dumps({"event": PARAMETER_CHANGED, "name": "controller.k_2", "t": "soon"}),
        event_text("controller", PARAMETER_CHANGED, CHANGE),
    ]
    changes = parameter_changes(texts)
    assert [c["name"] for c in changes] == ["controller.k_1", "controller.T_r"]
    assert change_note(changes[0]) == (
        "live parameter change at t = 2.000 s, step 2000: controller.k_1 10.0 -> 12.0 (ros2 param set on controller)"
    )


def test_a_recorded_change_is_a_note_of_its_run_and_a_line_in_its_figures(tmp_path: Path) -> None:
    p = defaults().with_values(**{"sim.duration": 0.5, "controller.algorithm": "composite"})
    custom = run_custom_data(dump_params_yaml(p), "composite", "offline", "sine")
    with BagWriter(tmp_path / "b", custom_data=custom) as bag:
        for topic, rows in simulate(p).topics.items():
            bag.add_topic(topic, "std_msgs/msg/Float64MultiArray")
            for i, blob in enumerate(LAYOUTS[topic].encode_many(rows)):
                bag.write(topic, 10 + i, blob)
        bag.add_topic(STATUS_TOPIC, STRING_TYPE)
        bag.write(STATUS_TOPIC, 5000, _string_cdr(event_text("controller", PARAMETER_CHANGED, {**CHANGE, "t": 0.3})))
    run = load_run(tmp_path / "b")
    assert [c["name"] for c in run.parameter_changes] == ["controller.k_1"]
    assert any(n.startswith("live parameter change at t = 0.300 s") for n in run.notes), run.notes
    fig, ax = plt.subplots()
    mark_changes(ax, [run], first_panel=True)
    (line,) = ax.lines
    assert list(line.get_xdata()) == [0.3, 0.3] and line.get_label() == "live parameter change"
    plt.close(fig)
