"""The analysis on real offline runs of the seed scenario (plant + controllers + power monitor)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from halfcar_ros.core.metrics import energy_balance, run_metrics
from halfcar_ros.core.params import defaults
from halfcar_ros.core.power import power_arrays
from halfcar_ros.topics import POWER, STATE


@pytest.fixture(scope="module")
def runs():
    from halfcar_ros.core.simulation import simulate

    out = {}
    for controller in ("passive", "conventional", "composite"):
        p = defaults().with_values(**{"controller.algorithm": controller, "sim.duration": 3.0})
        out[controller] = (simulate(p), p)
    return out


@pytest.mark.parametrize("controller", ["passive", "conventional", "composite"])
def test_recorded_power_equals_the_vectorised_recomputation(runs, controller: str) -> None:
    result, p = runs[controller]
    fields = result.as_fields()
    again = power_arrays(fields[STATE.name], p)
    for i, name in enumerate(POWER.fields):
        np.testing.assert_allclose(result.topics[POWER.name][:, i], again[name], rtol=1e-12, atol=1e-9, err_msg=name)


@pytest.mark.parametrize("controller", ["passive", "conventional", "composite"])
def test_energy_balance_of_a_closed_loop_run_closes(runs, controller: str) -> None:
    result, p = runs[controller]
    bal = energy_balance(result.as_fields()[STATE.name], p.vehicle)
    rel = abs(bal["residual"][-1]) / bal["W_gross"][-1]
    # sampled-data trapezoid at 1 kHz on the seed sine (whose rear onset is a kink): ~1e-5
    assert rel < 5e-5, rel
    assert bal["W_damp"][-1] > 0 and bal["W_tyre_damp"][-1] > 0


def test_metrics_of_real_runs_are_finite_where_defined(runs) -> None:
    for controller, (result, p) in runs.items():
        m = run_metrics(result.as_fields(), p)
        undefined = {k for k, e in m.items() if not np.isfinite(e["value"])}
        allowed = {"settling_time_heave", "settling_time_pitch"}
        if controller == "passive":
            allowed |= {k for k in m if k.startswith("estimate_")}
        else:
            allowed |= {"estimate_M_converge_time", "estimate_I_converge_time"}
        assert undefined <= allowed, (controller, undefined - allowed)
        # applied forces never exceed the actuator limit
        assert m["u_peak_front"]["value"] <= p.vehicle.u_max and m["u_peak_rear"]["value"] <= p.vehicle.u_max


def test_a_bag_without_parameters_is_analysed_with_defaults_and_says_so(tmp_path: Path, runs) -> None:
    from halfcar_ros.bag.metadata import run_custom_data
    from halfcar_ros.bag.record import write_topic_rows
    from halfcar_ros.cli.analyze import main

    result, _ = runs["passive"]
    bag = write_topic_rows(tmp_path / "bare", result.topics, run_custom_data(controller="passive"))
    with pytest.raises(SystemExit) as exit_info:
        main([str(bag), "--out", str(tmp_path / "out"), "--no-figures", "--quiet"])
    assert exit_info.value.code == 0
    doc = json.loads((tmp_path / "out" / "metrics.json").read_text())
    # nothing in the bag says who controlled it (custom_data's "passive" is only a recorder's file): unknown
    assert list(doc["runs"]) == ["unknown"] and doc["runs"]["unknown"]["builtin"] is False
    notes = doc["runs"]["unknown"]["notes"]
    assert any("defaults" in note for note in notes) and any("controller unknown" in note for note in notes)


def test_an_incomplete_run_is_refused_unless_partial_and_then_marked(tmp_path: Path, runs, capsys) -> None:
    """The states of a 3 s run that stop at 1.2 s (a run cut short): exit 2 and one line; --partial
    analyses it with a note and a warning.  A run_graph summary saying the run failed counts too."""
    from halfcar_ros.bag.metadata import run_custom_data
    from halfcar_ros.bag.record import write_topic_rows
    from halfcar_ros.cli.analyze import main
    from halfcar_ros.core.params import dump_params_yaml

    result, p = runs["composite"]
    custom = run_custom_data(params_yaml=dump_params_yaml(p), controller="composite", mode="lockstep", road="sine")
    cut = {topic: rows[rows[:, 1] <= 1200] for topic, rows in result.topics.items()}
    bag = write_topic_rows(tmp_path / "cut", cut, custom)
    with pytest.raises(SystemExit) as exit_info:
        main([str(bag), "--out", str(tmp_path / "out"), "--no-figures", "--quiet"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "not a complete run: 1201 of its 3001 states (last step 1200" in err, err
    assert "--partial" in err and not (tmp_path / "out").exists()
    with pytest.raises(SystemExit) as exit_info:
        main([str(bag), "--out", str(tmp_path / "out"), "--no-figures", "--quiet", "--partial"])
    assert exit_info.value.code == 0
    assert "warning" in capsys.readouterr().err
    (only,) = json.loads((tmp_path / "out" / "metrics.json").read_text())["runs"].values()
    assert any(note.startswith("INCOMPLETE RUN") for note in only["notes"]), only["notes"]

    rogue = {topic: rows.copy() for topic, rows in result.topics.items()}
    rogue[STATE.name][100:112, 2:] = np.nan  # 12 states of someone else's, full of NaN
    with pytest.raises(SystemExit) as exit_info:
        main([str(write_topic_rows(tmp_path / "nan", rogue, custom)), "--out", str(tmp_path / "o"), "--quiet"])
    assert exit_info.value.code == 2
    assert "12 states with non-finite values" in capsys.readouterr().err

    whole = write_topic_rows(tmp_path / "whole", result.topics, custom)
    (whole / "logs").mkdir()
    (whole / "logs" / "summary.json").write_text(json.dumps({"run": {"ok": False, "error": "controller exited"}}))
    with pytest.raises(SystemExit) as exit_info:
        main([str(whole), "--out", str(tmp_path / "out2"), "--no-figures", "--quiet"])
    assert exit_info.value.code == 2
    assert "run_graph reported: controller exited" in capsys.readouterr().err


def test_run_graph_warnings_beside_a_bag_become_notes_of_the_run(tmp_path: Path, runs) -> None:
    from halfcar_ros.bag.metadata import run_custom_data
    from halfcar_ros.bag.record import write_topic_rows
    from halfcar_ros.cli.analyze import main
    from halfcar_ros.core.params import dump_params_yaml

    result, p = runs["passive"]
    custom = run_custom_data(params_yaml=dump_params_yaml(p), controller="passive", mode="realtime", road="sine")
    bag = write_topic_rows(tmp_path / "held", result.topics, custom)
    (bag / "logs").mkdir()
    warning = "plant_simulator: the road row was late on 3 steps, and the road was held over them (road_holds)"
    plant = {"ticks": 4000.0, "deadline_misses": 12, "deadline_miss_episodes": 2, "period_error_p99_ms": 0.0123,
             "fallback_steps": 3}  # fmt: skip
    summary = {
        "run": {"ok": True, "mode": "realtime", "warnings": [warning]},
        "nodes": {"plant_simulator": plant},
        "machine_stalls": {"misses_in_machine_stalls": 9},
    }
    (bag / "logs" / "summary.json").write_text(json.dumps(summary))
    with pytest.raises(SystemExit) as exit_info:
        main([str(bag), "--out", str(tmp_path / "out"), "--no-figures", "--quiet"])
    assert exit_info.value.code == 0
    (only,) = json.loads((tmp_path / "out" / "metrics.json").read_text())["runs"].values()
    notes = only["notes"]
    assert f"run_graph warned: {warning}" in notes
    assert (
        "realtime timing (run_graph): plant deadline misses 12 of 4000 ticks (0.300 %) in 2 episodes, period error "
        "p99 0.012 ms, passive fallback on 3 steps; 9 of the misses during machine stalls (stall probe)"
    ) in notes


@pytest.mark.parametrize(
    "plant",
    [
        {"ticks": 4000.0, "deadline_misses": "many"},
        {"ticks": float("nan"), "deadline_misses": 1},
        {"ticks": float("inf"), "deadline_misses": 1},
        {"ticks": -5, "deadline_misses": 0},
        {"ticks": True, "deadline_misses": 0},
        {"deadline_misses": 3},
        "not a dict",
    ],
)
def test_a_malformed_run_graph_summary_gives_no_timing_note_and_no_error(plant: object) -> None:
    from halfcar_ros.cli.analyze import realtime_timing_note

    summary = {"run": {"mode": "realtime"}, "nodes": {"plant_simulator": plant}, "machine_stalls": None}
    assert realtime_timing_note(summary) is None


def test_the_timing_note_of_a_run_without_misses_says_nothing_of_stalls() -> None:
    from halfcar_ros.cli.analyze import realtime_timing_note

    plant = {"ticks": 5001.0, "deadline_misses": 0, "deadline_miss_episodes": 0, "fallback_steps": 0}
    summary = {"run": {"mode": "realtime"}, "nodes": {"plant_simulator": plant},
               "machine_stalls": {"misses_in_machine_stalls": 0}}  # fmt: skip
    assert realtime_timing_note(summary) == (
        "realtime timing (run_graph): plant deadline misses 0 of 5001 ticks (0.000 %), passive fallback on 0 steps"
    )
    assert realtime_timing_note({**summary, "run": {"mode": "lockstep"}}) is None
