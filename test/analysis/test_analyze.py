"""The analysis end to end on synthetic runs with known signals: metrics, figures, claims, the CLI."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from halfcar_ros.analysis import synthetic as syn
from halfcar_ros.analysis.figures import FIGURES
from halfcar_ros.analysis.report import analyze_runs
from halfcar_ros.analysis.runs import run_from_fields
from halfcar_ros.core.metrics import run_metrics, wk_magnitude
from halfcar_ros.core.params import defaults, dump_params_yaml

DURATION = 4.0
CLAIM_KEYS = ("ride", "smooth", "road_holding", "power", "estimates")


def _params(controller: str, duration: float = DURATION):
    return defaults().with_values(**{"controller.algorithm": controller, "sim.duration": duration})


# passive worst, conventional better, composite best by known factors
SCALES = {"passive": (1.0, 1.0), "conventional": (0.5, 1.0), "composite": (0.4, 0.8)}


def _runs(same_adaptive: bool = False, duration: float = DURATION):
    runs = []
    for controller, (acc, power) in SCALES.items():
        if same_adaptive and controller == "composite":
            acc, power = SCALES["conventional"]
        p = _params(controller, duration)
        rows = syn.synthetic_rows(p, controller, acc_scale=acc, power_scale=power)
        runs.append(run_from_fields(syn.as_fields(rows), p, source=f"synthetic:{controller}"))
    return runs


def test_run_metrics_of_a_synthetic_run_match_closed_forms() -> None:
    p = _params("composite")
    v = p.vehicle
    m = run_metrics(syn.as_fields(syn.synthetic_rows(p, "composite")), p)
    n = p.sim.steps + 1  # samples, both ends included
    val = {k: e["value"] for k, e in m.items()}
    # a sine sampled over whole periods plus one (zero) end sample
    assert val["body_acc_rms"] == pytest.approx(syn.ACC_AMP / math.sqrt(2) * math.sqrt((n - 1) / n), rel=1e-9)
    assert val["body_acc_peak"] == pytest.approx(syn.ACC_AMP, rel=1e-12)
    # after T_r = 1.5 s: 12.5 periods of the 5 Hz sine
    assert p.controller.T_r == 1.5
    assert val["body_acc_rms_after_ref"] == pytest.approx(syn.ACC_AMP / math.sqrt(2), rel=1e-3)
    assert val["pitch_acc_peak"] == pytest.approx(syn.PITCH_ACC_AMP, rel=1e-12)
    assert val["body_acc_weighted_rms"] == pytest.approx(
        float(wk_magnitude(syn.ACC_FREQ)) * syn.ACC_AMP / math.sqrt(2), rel=0.02
    )
    assert val["body_jerk_rms"] == pytest.approx(syn.ACC_AMP * 2 * math.pi * syn.ACC_FREQ / math.sqrt(2), rel=2e-3)
    assert val["settling_time_heave"] == pytest.approx(syn.TAU * math.log(50), abs=1.5e-3)
    assert val["settling_time_pitch"] == pytest.approx(syn.TAU * math.log(50), abs=1.5e-3)
    assert val["travel_peak_front"] == pytest.approx(syn.TRAVEL_F, rel=1e-12)
    assert val["travel_peak_ratio_rear"] == pytest.approx(syn.TRAVEL_R / v.travel_limit, rel=1e-12)
    assert val["tyre_load_ratio_peak_front"] == pytest.approx(syn.TYRE_F, rel=1e-9)
    assert val["tyre_load_ratio_peak_rear"] == pytest.approx(syn.TYRE_R, rel=1e-9)
    saturated = round(syn.SATURATED_UNTIL * p.sim.rate_hz) + 1
    assert val["u_saturated_share_front"] == pytest.approx(saturated / n, rel=1e-12)
    assert val["u_saturated_share_rear"] == 0.0
    assert val["u_peak_front"] == v.u_max
    # energy of the known power trace P = U_REAR RATE_REAR sin(pi t) over two periods
    consumed = syn.expected_consumed_energy(DURATION)
    assert val["energy_act_consumed"] == pytest.approx(consumed, rel=1e-5)
    assert val["energy_act_regen"] == pytest.approx(consumed, rel=1e-5)
    assert val["energy_act_net"] == pytest.approx(0.0, abs=1e-6 * consumed)
    assert val["energy_act_net_recorded"] == pytest.approx(val["energy_act_net"], abs=1e-9)
    assert val["u_sq_integral"] == pytest.approx(v.u_max**2 * syn.SATURATED_UNTIL + syn.U_REAR**2 * DURATION, rel=1e-9)
    # estimates: M_hat = M (1 + 0.1 exp(-t)) -> within 2 % after ln 5; I_hat: after ln(5)/2
    t_last = DURATION - p.sim.dt
    assert val["estimate_M_rel_error"] == pytest.approx(0.1 * math.exp(-t_last), rel=1e-9)
    assert val["estimate_I_rel_error"] == pytest.approx(-0.1 * math.exp(-2 * t_last), rel=1e-9)
    assert val["estimate_M_converge_time"] == pytest.approx(math.log(5), abs=1.5e-3)
    assert val["estimate_I_converge_time"] == pytest.approx(math.log(5) / 2, abs=1.5e-3)
    assert val["tracking_error_heave_peak"] == pytest.approx(syn.E1_0)
    for entry in m.values():
        assert set(entry) == {"value", "unit", "description"} and entry["description"]


def test_passive_run_has_no_estimates() -> None:
    p = _params("passive")
    m = run_metrics(syn.as_fields(syn.synthetic_rows(p, "passive")), p)
    assert math.isnan(m["estimate_M_final"]["value"]) and math.isnan(m["estimate_I_rel_error"]["value"])
    assert m["energy_act_consumed"]["value"] == 0.0 and m["u_peak_front"]["value"] == 0.0


def _verdicts(claims_md: str) -> list[str]:
    return re.findall(r"^### \d\. .+ — \*\*(holds|does not hold|not decided)\*\*$", claims_md, flags=re.M)


def test_analysis_end_to_end_writes_every_output(tmp_path: Path) -> None:
    doc = analyze_runs(_runs(), tmp_path)
    names = [name for name, _, _ in FIGURES] + ["energy_balance.png"]
    for name in names:
        data = (tmp_path / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, name
    assert sorted(doc["figures"]) == sorted(names)  # type: ignore[arg-type]
    loaded = json.loads((tmp_path / "metrics.json").read_text())
    assert list(loaded["runs"]) == ["passive", "conventional", "composite"]
    composite = loaded["runs"]["composite"]
    assert composite["controller"] == "composite" and composite["road"]["type"] == "sine"
    assert composite["params"]["vehicle.M"] == 1100.0
    assert composite["metrics"]["body_acc_peak"] == {
        "value": pytest.approx(0.4 * syn.ACC_AMP),
        "unit": "m/s^2",
        "description": composite["metrics"]["body_acc_peak"]["description"],
    }
    assert loaded["runs"]["passive"]["metrics"]["estimate_M_final"]["value"] is None  # nan -> null
    # the claims: all five hold for these scaled runs
    claims_md = (tmp_path / "claims.md").read_text()
    assert _verdicts(claims_md) == ["holds"] * 5
    assert [c["key"] for c in loaded["claims"][0]["claims"]] == list(CLAIM_KEYS)
    # metrics.md: one row per metric, runs as columns
    table = (tmp_path / "metrics.md").read_text()
    header = next(line for line in table.splitlines() if line.startswith("| metric"))
    assert header == "| metric | unit | `passive` | `conventional` | `composite` | description |"
    assert re.search(r"^\| body_acc_peak \| m/s\^2 \| 0\.8 \| 0\.4 \| 0\.32 \|", table, flags=re.M)


def test_claims_that_do_not_hold_and_that_cannot_be_decided(tmp_path: Path) -> None:
    # composite identical to conventional: not smoother, not more economical (1 % margin)
    analyze_runs(_runs(same_adaptive=True), tmp_path / "same", figures=False)
    verdicts = dict(zip(CLAIM_KEYS, _verdicts((tmp_path / "same" / "claims.md").read_text()), strict=True))
    assert verdicts == {
        "ride": "holds",
        "smooth": "does not hold",
        "road_holding": "holds",
        "power": "does not hold",
        "estimates": "holds",
    }
    # only a composite run: the comparisons cannot be made
    analyze_runs(_runs()[2:], tmp_path / "alone", figures=False)
    verdicts = dict(zip(CLAIM_KEYS, _verdicts((tmp_path / "alone" / "claims.md").read_text()), strict=True))
    assert verdicts == {
        "ride": "not decided",
        "smooth": "not decided",
        "road_holding": "not decided",
        "power": "not decided",
        "estimates": "holds",
    }


# ------------------------------------------------------------------------------------ via real bags
def _write_bags(tmp_path: Path) -> list[Path]:
    from halfcar_ros.bag.metadata import run_custom_data
    from halfcar_ros.bag.record import write_topic_rows

    bags = []
    for controller, (acc, power) in SCALES.items():
        p = _params(controller)
        rows = syn.synthetic_rows(p, controller, acc_scale=acc, power_scale=power)
        custom = run_custom_data(params_yaml=dump_params_yaml(p), controller=controller, mode="offline", road="sine")
        bags.append(write_topic_rows(tmp_path / controller, rows, custom))
    return bags


def test_analyze_cli_on_real_bags_equals_the_in_memory_analysis(tmp_path: Path, capsys) -> None:
    from halfcar_ros.cli.analyze import main

    bags = _write_bags(tmp_path)
    out = tmp_path / "report"
    with pytest.raises(SystemExit) as exit_info:
        main([*map(str, bags), "--out", str(out), "--no-figures", "--quiet"])
    assert exit_info.value.code == 0
    printed = capsys.readouterr().out
    assert printed.count("holds:") == 5
    from_bags = json.loads((out / "metrics.json").read_text())
    in_memory = analyze_runs(_runs(), tmp_path / "memory", figures=False)
    for name, run in in_memory["runs"].items():  # type: ignore[union-attr]
        assert from_bags["runs"][name]["controller"] == name
        assert from_bags["runs"][name]["mode"] == "offline"
        for metric, entry in run["metrics"].items():
            got = from_bags["runs"][name]["metrics"][metric]["value"]
            if entry["value"] is None:
                assert got is None, metric
            else:
                assert got == pytest.approx(entry["value"], rel=1e-12, abs=1e-15), metric


def _fails(argv: list[str], capsys) -> str:
    from halfcar_ros.cli.analyze import main

    with pytest.raises(SystemExit) as exit_info:
        main([*argv, "--quiet"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    return err


def test_analyze_cli_bad_input_gives_one_line_and_exit_2(tmp_path: Path, capsys) -> None:
    out = str(tmp_path / "out")
    assert "no such file" in _fails([str(tmp_path / "missing"), "--out", out], capsys)
    text = tmp_path / "notes.txt"
    text.write_text("not a bag\n")
    assert "notes.txt" in _fails([str(text), "--out", out], capsys)
    empty = tmp_path / "empty_dir"
    empty.mkdir()
    assert "empty_dir" in _fails([str(empty), "--out", out], capsys)
    full = tmp_path / "full"
    full.mkdir()
    (full / "keep.txt").write_text("x")
    assert "--force" in _fails([str(text), "--out", str(full)], capsys)


def test_analyze_cli_force_overwrites_its_own_files_only(tmp_path: Path, capsys) -> None:
    from halfcar_ros.cli.analyze import main

    bags = _write_bags(tmp_path)
    out = tmp_path / "report"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    (out / "metrics.json").write_text("old")
    with pytest.raises(SystemExit) as exit_info:
        main([str(bags[0]), "--out", str(out), "--force", "--no-figures", "--quiet"])
    assert exit_info.value.code == 0
    assert (out / "keep.txt").read_text() == "mine"
    assert json.loads((out / "metrics.json").read_text())["runs"]["passive"]["controller"] == "passive"
    assert np.isfinite(
        json.loads((out / "metrics.json").read_text())["runs"]["passive"]["metrics"]["body_acc_rms"]["value"]
    )


def test_runs_of_different_scenarios_are_judged_and_drawn_separately(tmp_path: Path, monkeypatch) -> None:
    import halfcar_ros.analysis.figures as figures_module

    monkeypatch.setattr(figures_module, "FIGURES", FIGURES[:1])  # one figure per scenario is enough here
    fast = defaults().with_values(**{"controller.algorithm": "composite", "sim.duration": 1.0, "road.speed": 10.0})
    runs = [
        run_from_fields(syn.as_fields(syn.synthetic_rows(fast, "composite")), fast, source="b"),
        *(_runs(duration=1.0)[::-1]),  # composite, conventional, passive of another scenario, in reverse
    ]
    doc = analyze_runs(runs, tmp_path)
    # duplicate names are made unique; runs are ordered by scenario, then passive, conventional, composite
    names = ["b", "passive", "conventional", "synthetic:composite"]
    assert list(doc["runs"]) == names  # type: ignore[call-overload]
    assert [group["runs"] for group in doc["claims"]] == [names[:1], names[1:]]  # type: ignore[attr-defined]
    figures = set(doc["figures"])  # type: ignore[arg-type]
    assert {"scenario1_body.png", "scenario2_body.png", "scenario2_energy_balance.png"} <= figures
    assert all((tmp_path / name).is_file() for name in figures)


def test_an_interrupted_analysis_leaves_no_output_folder(tmp_path: Path, monkeypatch) -> None:
    """Ctrl-C half way (some figures written): no --out, no staging folder; a rerun needs no --force."""
    from halfcar_ros.analysis import report
    from halfcar_ros.cli.analyze import main

    bags = _write_bags(tmp_path)
    real = report.analyze_runs

    def interrupted(runs, out_dir, **kwargs):
        (out_dir / "body.png").write_bytes(b"half a figure")
        raise KeyboardInterrupt

    monkeypatch.setattr(report, "analyze_runs", interrupted)
    out = tmp_path / "deeper" / "report"
    with pytest.raises(SystemExit) as exit_info:
        main([*map(str, bags), "--out", str(out), "--no-figures", "--quiet"])
    assert exit_info.value.code == 130
    assert not out.exists() and not (tmp_path / "deeper").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    monkeypatch.setattr(report, "analyze_runs", real)
    with pytest.raises(SystemExit) as exit_info:
        main([*map(str, bags), "--out", str(out), "--no-figures", "--quiet"])
    assert exit_info.value.code == 0 and (out / "metrics.json").is_file()
    assert oct(out.stat().st_mode & 0o777) != oct(0o700)
