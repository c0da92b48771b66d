"""Which parameters a recorded run is analysed with: the nodes' own (``/halfcar/parameters``), else the recorder's."""

from __future__ import annotations

import json
import struct
from pathlib import Path

from halfcar_ros.analysis.runs import load_run
from halfcar_ros.bag.metadata import run_custom_data
from halfcar_ros.bag.writer import BagWriter
from halfcar_ros.core.params import defaults, dump_params_yaml
from halfcar_ros.topics import PARAMETERS_TOPIC, STATE, STRING_TYPE


def _string_cdr(text: str) -> bytes:
    data = text.encode("utf-8") + b"\x00"
    return b"\x00\x01\x00\x00" + struct.pack("<I", len(data)) + data


def _bag(path: Path, announced: dict[str, dict[str, float | str]], extra: tuple[str, ...] = ()) -> Path:
    recorder = defaults()
    custom = run_custom_data(
        params_yaml=dump_params_yaml(recorder), controller="composite", mode="lockstep", road="sine"
    )
    with BagWriter(path, custom_data=custom) as bag:
        bag.add_topic(PARAMETERS_TOPIC, STRING_TYPE)
        stamp = 1
        for node, overrides in announced.items():
            body = {"node": node, "params_yaml": dump_params_yaml(defaults().with_values(**overrides))}
            bag.write(PARAMETERS_TOPIC, stamp, _string_cdr(json.dumps(body)))
            stamp += 1
        for text in extra:
            bag.write(PARAMETERS_TOPIC, stamp, _string_cdr(text))
            stamp += 1
        bag.add_topic(STATE.name, "std_msgs/msg/Float64MultiArray")
        bag.write(STATE.name, stamp, STATE.encode([0.0] * STATE.size))
    return path


def test_truth_from_the_plant_and_the_control_law_from_the_controller(tmp_path: Path) -> None:
    run = load_run(
        _bag(
            tmp_path / "b",
            {
                "road_profile": {},
                "plant_simulator": {"vehicle.M": 1300.0, "controller.M_hat_0": 900.0},
                "controller": {
                    "controller.algorithm": "conventional",
                    "controller.M_hat_0": 1200.0,
                    "vehicle.k_f": 18000.0,
                },
                "power_monitor": {},
            },
        )
    )
    assert run.params.vehicle.M == 1300.0  # the plant's, though every other node and the recorder say 1100
    assert run.params.vehicle.k_f == 16000.0  # the controller's model of the spring is not the truth
    assert run.params.controller.M_hat_0 == 1200.0 and run.controller == "conventional"
    notes = "\n".join(run.notes)
    assert "controller ran with other parameters than plant_simulator: vehicle.M 1100.0" in notes
    assert "vehicle.k_f 18000.0 (plant_simulator: 16000.0)" in notes
    assert "power_monitor ran with other parameters than plant_simulator: vehicle.M" in notes
    assert "the recorder's parameters differ from the nodes' in controller.M_hat_0, controller.algorithm" in notes


def test_a_bag_without_the_nodes_parameters_is_analysed_with_the_recorders(tmp_path: Path) -> None:
    run = load_run(_bag(tmp_path / "b", {}))
    assert run.params.flat() == defaults().flat()
    assert run.controller == "unknown"  # the recorder's "composite" is what it was told, not who controlled
    assert not any("ran with" in note for note in run.notes)


def test_a_malformed_parameters_message_is_a_note_and_ignored(tmp_path: Path) -> None:
    run = load_run(_bag(tmp_path / "b", {"plant_simulator": {"vehicle.M": 1250.0}}, extra=("not json", '{"node": 1}')))
    assert run.params.vehicle.M == 1250.0
    assert sum("is not a node's parameters; ignored" in note for note in run.notes) == 2


def test_a_remapped_node_counts_by_its_role_and_unknown_announcers_are_ignored(tmp_path: Path) -> None:
    recorder = defaults()
    custom = run_custom_data(
        params_yaml=dump_params_yaml(recorder), controller="composite", mode="lockstep", road="sine"
    )
    plant = {
        "node": "my_plant",
        "role": "plant_simulator",
        "params_yaml": dump_params_yaml(defaults().with_values(**{"vehicle.M": 1250.0})),
    }
    stranger = {"node": "someone", "params_yaml": dump_params_yaml(defaults().with_values(**{"vehicle.M": 900.0}))}
    for name, bodies in (("remapped", [plant]), ("strangers", [stranger])):
        with BagWriter(tmp_path / name, custom_data=custom) as bag:
            bag.add_topic(PARAMETERS_TOPIC, STRING_TYPE)
            for stamp, body in enumerate(bodies, 1):
                bag.write(PARAMETERS_TOPIC, stamp, _string_cdr(json.dumps(body)))
            bag.add_topic(STATE.name, "std_msgs/msg/Float64MultiArray")
            bag.write(STATE.name, 10, STATE.encode([0.0] * STATE.size))
    assert load_run(tmp_path / "remapped").params.vehicle.M == 1250.0
    run = load_run(tmp_path / "strangers")
    assert run.params.vehicle.M == 1100.0  # the recorder's: no node of the graph announced
    assert any("came from no node of the graph (someone)" in note for note in run.notes), run.notes
