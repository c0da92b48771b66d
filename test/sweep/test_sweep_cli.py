"""``sweep`` end to end in this process: rows, the same metrics and claims as analyze, resume, summary."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from halfcar_ros.analysis.claims import HOLDS, evaluate
from halfcar_ros.analysis.runs import run_from_fields
from halfcar_ros.cli.sweep import run
from halfcar_ros.core.metrics import run_metrics
from halfcar_ros.core.simulation import simulate
from halfcar_ros.sweep.grid import load_grid
from halfcar_ros.sweep.report import wilson


def test_rows_carry_every_axis_metric_and_claim_computed_as_analyze_does(small_grid: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert run([str(small_grid), "--out", str(out), "--workers", "0", "--quiet"]) == 0
    rows = pd.read_parquet(out / "results.parquet")
    csv = pd.read_csv(out / "results.csv")
    grid = load_grid(small_grid)
    assert len(rows) == len(csv) == grid.size * 3
    assert list(rows["scenario"]) == [i for i in range(grid.size) for _ in range(3)]
    np.testing.assert_allclose(rows["body_acc_weighted_rms"], csv["body_acc_weighted_rms"], rtol=1e-15)
    assert set(grid.columns) <= set(rows.columns) and (rows["status"] == "ok").all()
    # one scenario recomputed with the scalar core and analyze's own functions
    index = 5
    values, labels = grid.scenario_values(index)
    runs, metrics = [], {}
    for controller in grid.controllers:
        p = grid.run_params(values, controller)
        metrics[controller] = run_metrics(simulate(p).as_fields(), p)
        runs.append(run_from_fields(simulate(p).as_fields(), p, name=controller, controller=controller))
    claims = {c.key: c for c in evaluate(runs, metrics)}
    mine = rows[rows["scenario"] == index].set_index("controller")
    for controller in grid.controllers:
        for name, m in metrics[controller].items():
            got, want = float(mine.loc[controller, name]), m["value"]
            assert (math.isnan(got) and math.isnan(want)) or got == pytest.approx(want, rel=1e-12, abs=1e-300), name
        for axis, value in labels.items():
            assert mine.loc[controller, axis] == value
        for key, claim in claims.items():
            assert mine.loc[controller, f"claim_{key}"] == claim.verdict
            margin = float(mine.loc[controller, f"margin_{key}"])
            assert (math.isnan(margin) and math.isnan(claim.margin)) or margin == pytest.approx(claim.margin)
            assert (margin > 0) == (claim.verdict == HOLDS) or math.isnan(margin)
    summary = (out / "summary.md").read_text()
    assert "## Share of scenarios where each claim holds" in summary and "95 % CI" in summary
    assert (out / "claims_share.png").stat().st_size > 0 and (out / "metric_distributions.png").is_file()
    assert "RBD-FAST" in summary or "Spearman" in summary


def test_an_interrupted_sweep_resumes_and_skips_finished_chunks(small_grid: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert run([str(small_grid), "--out", str(out), "--workers", "0", "--quiet"]) == 0
    reference = pd.read_parquet(out / "results.parquet")
    parts = sorted((out / "parts").glob("chunk-*.parquet"))
    assert len(parts) == 8
    # as if interrupted: three chunks and the merged files never written
    for lost in parts[2:5]:
        lost.unlink()
    (out / "results.parquet").unlink()
    (out / "results.csv").unlink()
    kept = {p.name: p.stat().st_mtime_ns for p in parts if p.exists()}
    assert run([str(small_grid), "--out", str(out), "--workers", "0", "--quiet"]) == 0
    assert {p.name: p.stat().st_mtime_ns for p in parts if p.name in kept} == kept  # finished chunks not rerun
    pd.testing.assert_frame_equal(pd.read_parquet(out / "results.parquet"), reference)
    manifest = json.loads((out / "sweep.json").read_text())
    assert manifest["scenarios"] == 16 and manifest["chunks"] == 8


def test_another_grid_in_the_same_folder_is_refused(small_grid: Path, tmp_path: Path, capsys) -> None:
    from halfcar_ros.cli.sweep import main

    out = tmp_path / "out"
    assert run([str(small_grid), "--out", str(out), "--workers", "0", "--quiet"]) == 0
    small_grid.write_text(small_grid.read_text().replace("count: 2", "count: 3"))
    with pytest.raises(SystemExit) as exited:
        main([str(small_grid), "--out", str(out), "--workers", "0", "--quiet"])
    assert exited.value.code == 2
    assert "holds a sweep of another grid" in capsys.readouterr().err


def test_wilson_interval_against_known_values() -> None:
    lo, hi = wilson(0, 24)
    assert lo == 0.0 and hi == pytest.approx(0.1380, abs=1e-4)  # the "rule of three" region, exact formula
    lo, hi = wilson(8, 24)
    assert (lo, hi) == (pytest.approx(0.1797, abs=1e-4), pytest.approx(0.5329, abs=1e-4))
