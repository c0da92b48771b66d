"""Who controlled a recorded run: mislabelling is impossible (bags made with the bag writer, as their sources do).

The cases: a bag from an external controller (announced, or not); an older bag without the recorded
publishers of /halfcar/command (the issue's: an external controller beside a plant whose params file
says composite); the built-in controller's own bags, new and old; a run commanded by two.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import Any

import numpy as np

from halfcar_ros.analysis.claims import UNDECIDED, evaluate
from halfcar_ros.analysis.runs import load_run, run_from_fields
from halfcar_ros.bag.metadata import KEY_COMMAND_PUBLISHERS, publishers_text, run_custom_data
from halfcar_ros.bag.record import write_topic_rows
from halfcar_ros.bag.writer import BagWriter
from halfcar_ros.core.metrics import run_metrics
from halfcar_ros.core.params import defaults, dump_params_yaml
from halfcar_ros.core.simulation import simulate
from halfcar_ros.topics import LAYOUTS, PARAMETERS_TOPIC, STRING_TYPE

PLANT = {"node": "plant_simulator", "role": "plant_simulator", "params_yaml": dump_params_yaml(defaults())}
OURS = {"node": "controller", "role": "controller", "params_yaml": dump_params_yaml(defaults()),
        "controller": "composite", "builtin": True}  # fmt: skip
OURS_OLD = {"node": "controller", "role": "controller", "params_yaml": dump_params_yaml(defaults())}


def _string_cdr(text: str) -> bytes:
    data = text.encode("utf-8") + b"\x00"
    return b"\x00\x01\x00\x00" + struct.pack("<I", len(data)) + data


def _bag(path: Path, announced: list[dict[str, Any]], publishers: list[str] | None, mode: str = "lockstep") -> Path:
    """A recorder-like bag of a short run: its custom_data (the recorder's params file says composite),
    the announcements, the states; ``publishers`` None: a bag of a version that did not record them."""
    extra = {} if publishers is None else {KEY_COMMAND_PUBLISHERS: publishers_text([{"node": n} for n in publishers])}
    custom = run_custom_data(dump_params_yaml(defaults()), "composite", mode, "sine", extra=extra)
    run = simulate(defaults().with_values(**{"sim.duration": 0.2}))
    with BagWriter(path, custom_data=custom) as bag:
        bag.add_topic(PARAMETERS_TOPIC, STRING_TYPE)
        for stamp, body in enumerate(announced, 1):
            bag.write(PARAMETERS_TOPIC, stamp, _string_cdr(json.dumps(body)))
        for topic, rows in run.topics.items():
            bag.add_topic(topic, "std_msgs/msg/Float64MultiArray")
            for i, blob in enumerate(LAYOUTS[topic].encode_many(rows)):
                bag.write(topic, 100 + i, blob)
    return path


def test_an_external_controller_that_announced_itself_is_named_by_its_announcement(tmp_path: Path) -> None:
    mine = {"node": "my_ctrl", "role": "controller", "controller": "lqr-v2"}
    run = load_run(_bag(tmp_path / "b", [PLANT, mine], ["my_ctrl"]))
    assert run.controller == "external:lqr-v2" and not run.builtin
    assert run.params.vehicle.M == 1100.0  # the truth is still the plant's
    assert any("not one of halfcar_ros's laws" in note for note in run.notes)


def test_an_external_controller_that_announced_nothing_is_named_after_its_node(tmp_path: Path) -> None:
    run = load_run(_bag(tmp_path / "b", [PLANT], ["skyhook_node"]))
    assert run.controller == "external:skyhook_node" and not run.builtin
    assert any("announced nothing" in note for note in run.notes)


def test_an_older_bag_without_the_publishers_and_no_controller_announcement_is_unknown(tmp_path: Path) -> None:
    """The issue's run: a foreign controller beside a plant whose file says composite: not composite."""
    run = load_run(_bag(tmp_path / "b", [PLANT], None))
    assert run.controller == "unknown" and not run.builtin
    (note,) = [n for n in run.notes if n.startswith("controller unknown")]
    assert "neither a controller's announcement nor the publishers of /halfcar/command" in note
    assert "'composite', which is not evidence" in note
    bare = load_run(_bag(tmp_path / "bare", [], None))  # without /halfcar/parameters at all
    assert bare.controller == "unknown"


def test_the_built_in_controller_is_named_by_its_own_word(tmp_path: Path) -> None:
    conventional = {**OURS, "params_yaml": dump_params_yaml(defaults().with_values(
        **{"controller.algorithm": "conventional"})), "controller": "conventional"}  # fmt: skip
    assert load_run(_bag(tmp_path / "new", [PLANT, conventional], ["controller"])).controller == "conventional"
    # a bag of a version that recorded no publishers: that version's announcement of its controller
    old = {**OURS_OLD, "params_yaml": conventional["params_yaml"]}
    assert load_run(_bag(tmp_path / "old", [PLANT, old], None)).controller == "conventional"


def test_a_built_in_announcement_counts_only_from_a_node_that_commanded(tmp_path: Path) -> None:
    # the built-in controller announced but the commands came from someone else
    run = load_run(_bag(tmp_path / "a", [PLANT, OURS], ["ecu_bridge"]))
    assert run.controller == "external:ecu_bridge"
    assert any("controller announced itself as the controller but was not seen" in note for note in run.notes)
    # both commanded: a run of neither law alone
    both = load_run(_bag(tmp_path / "b", [PLANT, OURS], ["controller", "ecu_bridge"]))
    assert both.controller == "external:ecu_bridge" and not both.builtin
    assert any("controller (composite) published /halfcar/command too" in note for note in both.notes)
    # an announcement in the new format without the built-in mark is not the built-in controller
    assert load_run(_bag(tmp_path / "c", [PLANT, OURS_OLD], ["controller"])).controller == "external:controller"


def test_an_offline_bag_is_the_law_simulate_ran(tmp_path: Path) -> None:
    p = defaults().with_values(**{"sim.duration": 0.2, "controller.algorithm": "skyhook"})
    custom = run_custom_data(dump_params_yaml(p), "skyhook", "offline", "sine")
    run = load_run(write_topic_rows(tmp_path / "sim", simulate(p).topics, custom))
    assert run.controller == "skyhook" and run.builtin


def test_an_external_run_is_shown_beside_the_built_in_ones_and_never_judged() -> None:
    """Same scenario: passive, composite and an external run.  Every metric of the external run is
    computed and in every claim's table; the verdicts are those of the built-in runs alone."""
    base = defaults().with_values(**{"sim.duration": 1.0})
    laws = [base.with_values(**{"controller.algorithm": c}) for c in ("passive", "composite")]
    runs = [run_from_fields(simulate(p).as_fields(), p) for p in laws]
    theirs = simulate(base.with_values(**{"controller.algorithm": "skyhook"}))
    runs.append(run_from_fields(theirs.as_fields(), base, name="external:sky", controller="external:sky"))
    metrics = {r.name: run_metrics(r.topics, r.params, estimates=None if r.builtin else True) for r in runs}
    assert np.isfinite(metrics["external:sky"]["body_acc_weighted_rms"]["value"])
    alone = evaluate(runs[:2], {r.name: metrics[r.name] for r in runs[:2]})
    beside = evaluate(runs, metrics)
    for a, b in zip(alone, beside, strict=True):
        assert (a.verdict, a.checks) == (b.verdict, b.checks)
        assert all("external:sky" in values for _quantity, _unit, values in b.rows)
        assert any("not judged: external:sky" in note for note in b.notes)
    only_theirs = evaluate(runs[2:], {"external:sky": metrics["external:sky"]})
    assert all(claim.verdict == UNDECIDED for claim in only_theirs)


def test_an_external_controllers_own_controller_state_gives_its_estimate_metrics(tmp_path: Path) -> None:
    """doc/external-controller.md: any fields, t and k first; M_hat and I_hat make the estimate metrics."""
    from halfcar_ros.topics import TopicLayout

    path = _bag(tmp_path / "b", [PLANT], ["my_ctrl"])
    mine = TopicLayout("/halfcar/controller_state", ("t", "k", "M_hat", "I_hat"), "an external controller's")
    (tmp_path / "c").mkdir()
    run = load_run(path)
    states = run.topics["/halfcar/state"]
    n = states["t"].size - 1
    rows = np.column_stack([states["t"][:n], states["k"][:n], np.full(n, 1111.0), np.full(n, 575.0)])
    custom = run_custom_data(dump_params_yaml(defaults()), "composite", "lockstep", "sine",
                             extra={KEY_COMMAND_PUBLISHERS: publishers_text([{"node": "my_ctrl"}])})  # fmt: skip
    with BagWriter(tmp_path / "c" / "bag", custom_data=custom) as bag:
        bag.add_topic(PARAMETERS_TOPIC, STRING_TYPE)
        bag.write(PARAMETERS_TOPIC, 1, _string_cdr(json.dumps(PLANT)))
        for topic in ("/halfcar/state", "/halfcar/road", "/halfcar/power"):
            layout = LAYOUTS[topic]
            bag.add_topic(topic, "std_msgs/msg/Float64MultiArray")
            table = np.column_stack([run.topics[topic][f] for f in layout.fields])
            for i, blob in enumerate(layout.encode_many(table)):
                bag.write(topic, 100 + i, blob)
        bag.add_topic(mine.name, "std_msgs/msg/Float64MultiArray")
        for i, blob in enumerate(mine.encode_many(rows)):
            bag.write(mine.name, 100 + i, blob)
    theirs = load_run(tmp_path / "c" / "bag")
    assert theirs.controller == "external:my_ctrl"
    m = run_metrics(theirs.topics, theirs.params, estimates=True)
    assert m["estimate_M_final"]["value"] == 1111.0
    assert m["estimate_I_rel_error"]["value"] == (575.0 - 580.0) / 580.0
    assert np.isnan(m["tracking_error_heave_rms"]["value"])  # no e_1 published: n/a
