"""The rows of a sweep: one per scenario x controller, computed for one task (a chunk of scenarios).

A row holds the scenario's index, the controller, every axis value, the run's status, every metric
of ``analyze`` (:func:`halfcar_ros.core.metrics.run_metrics`, the same code) and, for each claim of
:mod:`halfcar_ros.analysis.claims` (the same rules as ``analyze``'s claims.md), the scenario's
verdict and margin: ``claim_<key>`` (holds / does not hold / not decided) and ``margin_<key>``
(positive where the claim holds; :attr:`~halfcar_ros.analysis.claims.Claim.margin`).  The claims
compare the controllers of one scenario, so every row of a scenario carries the same verdicts.

:func:`run_task` is what a Dask worker (or the sweep's own process) runs: the scenarios' runs
through the batch engine (:func:`halfcar_ros.core.batch.run_batch`), then their metrics and claims.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from halfcar_ros.analysis.claims import STATEMENTS, UNDECIDED, Claim, evaluate
from halfcar_ros.analysis.runs import Run
from halfcar_ros.core.batch import STATUS_TEXT, run_batch
from halfcar_ros.core.metrics import Metric, run_metrics
from halfcar_ros.core.params import ParamValue, params_from_mapping

#: the claim keys, in the order of the abstract
CLAIM_KEYS: tuple[str, ...] = tuple(key for key, _, _ in STATEMENTS)


@dataclass(frozen=True)
class Task:
    """One chunk of a sweep, self-contained (a worker needs no file): base values, controllers, scenarios."""

    chunk: int
    source: str
    base_values: dict[str, ParamValue]
    base_dir: str
    controllers: tuple[str, ...]
    #: (scenario index, parameter values {name[@controller]: value}, axis labels {column: value})
    scenarios: tuple[tuple[int, dict[str, ParamValue], dict[str, ParamValue]], ...]


def run_values(
    base_values: Mapping[str, ParamValue], values: Mapping[str, ParamValue], controller: str
) -> dict[str, ParamValue]:
    """The flat parameter values of one run: base, the scenario's (``name@controller`` only for that
    controller) and the control law."""
    out = dict(base_values)
    for name, value in values.items():
        param, _, scope = name.partition("@")
        if not scope or scope == controller:
            out[param] = value
    out["controller.algorithm"] = controller
    return out


def run_task(task: Task) -> pd.DataFrame:
    """Every row of ``task`` (see the module docstring), scenario by scenario, controllers in the grid's order."""
    base_dir = Path(task.base_dir)
    params = [
        params_from_mapping(run_values(task.base_values, values, c), task.source, base_dir)
        for _, values, _ in task.scenarios
        for c in task.controllers
    ]
    runs = run_batch(params)
    rows: list[dict[str, Any]] = []
    n_c = len(task.controllers)
    for i, (index, _, labels) in enumerate(task.scenarios):
        group = runs[i * n_c : (i + 1) * n_c]
        metrics: dict[str, dict[str, Metric]] = {}
        claim_runs: list[Run] = []
        for controller, run in zip(task.controllers, group, strict=True):
            if run.ok:
                metrics[controller] = run_metrics(run.result.as_fields(), run.result.params)
                claim_runs.append(Run(controller, "sweep", run.result.params, {}, controller))
        claims = {c.key: c for c in evaluate(claim_runs, metrics)} if claim_runs else {}
        for controller, run in zip(task.controllers, group, strict=True):
            row: dict[str, Any] = {"scenario": index, "controller": controller, **labels}
            row["status"] = STATUS_TEXT[run.status]
            row.update({name: m["value"] for name, m in metrics.get(controller, {}).items()})
            for key in CLAIM_KEYS:
                claim: Claim | None = claims.get(key)
                row[f"claim_{key}"] = claim.verdict if claim is not None else UNDECIDED
                row[f"margin_{key}"] = claim.margin if claim is not None else math.nan
            rows.append(row)
    return pd.DataFrame(rows)
