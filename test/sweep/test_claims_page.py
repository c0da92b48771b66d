"""doc/claims.md is what the code computes: the study's first scenarios, rerun now, equal the rows `make sweep` kept.

``scripts/update_claims.py`` keeps the rows of the study's first scenarios in
doc/claims/check_rows.csv; a change that moves any metric, margin or verdict of them fails here
until ``make sweep`` has written the page again.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pandas as pd

from halfcar_ros.sweep.grid import load_grid, task_of
from halfcar_ros.sweep.results import run_task

ROOT = Path(__file__).resolve().parents[2]
STUDY = ROOT / "config" / "sweep_study.yaml"
CHECK = ROOT / "doc" / "claims" / "check_rows.csv"


def test_the_claims_page_rows_are_what_the_code_computes_now() -> None:
    kept = pd.read_csv(CHECK)
    grid = load_grid(STUDY)
    indices = sorted(int(i) for i in kept["scenario"].unique())
    # through a CSV, as the kept rows went, so both sides have the same types
    now = pd.read_csv(io.StringIO(run_task(task_of(grid, 0, indices)).to_csv(index=False)))
    assert list(now.columns) == list(kept.columns)
    assert len(now) == len(kept) == len(indices) * len(grid.controllers)
    stale = "doc/claims.md is stale: run `make sweep` and commit doc/claims.md and doc/claims/"
    for column in kept.columns:
        a, b = kept[column], now[column]
        if pd.api.types.is_numeric_dtype(a) and pd.api.types.is_numeric_dtype(b):
            same = np.isclose(a.to_numpy(float), b.to_numpy(float), rtol=1e-9, atol=1e-12, equal_nan=True)
        else:
            same = (a.astype(str) == b.astype(str)).to_numpy()
        assert same.all(), f"{stale} ({column} differs in {int((~same).sum())} rows)"
