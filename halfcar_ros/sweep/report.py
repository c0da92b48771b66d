"""``summary.md`` of a sweep: where each claim holds, by how much, and what decides it.

From ``results.parquet`` (one row per scenario x controller), per scenario:

* each claim's share of holding among the scenarios where it was decided, with the Wilson 95 %
  score interval (exact coverage near 0 and 1 matters here: several claims hold almost never);
* the share by value of each axis (a sampled float axis by quintiles): the conditions under which
  a claim holds;
* the head-to-head of the two adaptive laws on comfort (a_w), peaks and energy: the share of
  scenarios where the composite law is lower by at least the claims' margin, and the median
  relative difference;
* the most influential axes per claim (:mod:`halfcar_ros.sweep.influence`, SALib);

and the figures of :mod:`halfcar_ros.sweep.figures`.
"""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd

from halfcar_ros.analysis.claims import FAILS, HOLDS, MARGIN, STATEMENTS
from halfcar_ros.sweep import figures
from halfcar_ros.sweep.grid import Grid
from halfcar_ros.sweep.influence import Influence, rank
from halfcar_ros.sweep.results import CLAIM_KEYS

#: head-to-head metrics: (label, metric column)
HEAD_TO_HEAD: tuple[tuple[str, str], ...] = (
    ("comfort: a_w (ISO 2631-1 weighted heave acceleration)", "body_acc_weighted_rms"),
    ("peak heave acceleration", "body_acc_peak"),
    ("peak pitch acceleration", "pitch_acc_peak"),
    ("consumed actuator energy", "energy_act_consumed"),
)


def wilson(k: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score 95 % interval of a share ``k / n`` (nan, nan for n = 0)."""
    if n == 0:
        return math.nan, math.nan
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def scenario_table(rows: pd.DataFrame, grid: Grid) -> pd.DataFrame:
    """One row per scenario: axis values, claim verdicts and margins, and the composite-vs-conventional
    relative differences ``gain_<metric>`` = (conventional - composite)/conventional."""
    first = rows.drop_duplicates("scenario").set_index("scenario")
    keep = [*grid.columns, *(f"claim_{k}" for k in CLAIM_KEYS), *(f"margin_{k}" for k in CLAIM_KEYS)]
    out = first[keep].copy()
    if {"conventional", "composite"} <= set(grid.controllers):
        by = rows.set_index(["scenario", "controller"])
        for _, metric in HEAD_TO_HEAD:
            conv = by.xs("conventional", level="controller")[metric]
            comp = by.xs("composite", level="controller")[metric]
            out[f"gain_{metric}"] = (conv - comp) / conv.abs()
    return out.reset_index()


def _bins(column: pd.Series) -> pd.Series:
    """A column's values as groups: itself when it has few distinct values, else quintiles (ordered)."""
    if column.nunique() <= 8 or not pd.api.types.is_numeric_dtype(column):
        return column.astype(str) if not pd.api.types.is_numeric_dtype(column) else column
    return pd.qcut(column, 5, duplicates="drop")


def _shown(value: object) -> str:
    if isinstance(value, pd.Interval):
        return f"{value.left:.4g} - {value.right:.4g}"
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def _share_line(verdicts: pd.Series) -> tuple[str, int, int]:
    decided = verdicts[verdicts.isin([HOLDS, FAILS])]
    k, n = int((decided == HOLDS).sum()), len(decided)
    lo, hi = wilson(k, n)
    text = f"{k}/{n} = {k / n:.1%} (95 % CI {lo:.1%} - {hi:.1%})" if n else "not decided in any scenario"
    return text, k, n


Influences = dict[str, tuple[list[Influence], str]]


def influences(table: pd.DataFrame, grid: Grid) -> Influences:
    """Each claim's influential axes (:func:`halfcar_ros.sweep.influence.rank`), by claim key."""
    return {key: rank(table, list(grid.columns), f"margin_{key}") for key in CLAIM_KEYS}


def render(table: pd.DataFrame, grid: Grid, figure_names: list[str], ranked: Influences | None = None) -> str:
    """The summary's Markdown."""
    lines = [
        "# Where the claims hold",
        "",
        f"{len(table)} scenarios x {len(grid.controllers)} controllers ({', '.join(grid.controllers)}) from "
        f"`{grid.source}`; axes: {', '.join(f'`{c}`' for c in grid.columns) or 'none'}"
        + (f"; {grid.count} points by {grid.method} (seed {grid.seed})" if grid.method else "")
        + f'. Rules: those of `analyze` (claims.md); "lower" means lower by at least {MARGIN:.0%}. A claim\'s '
        "margin is positive exactly where it holds (its tightest check, relative).",
        "",
        "## Share of scenarios where each claim holds",
        "",
        "| claim | holds in | median margin |",
        "|---|---|---|",
    ]
    for key, statement, _ in STATEMENTS:
        text, _, _ = _share_line(table[f"claim_{key}"])
        lines.append(f"| {key}: {statement} | {text} | {table[f'margin_{key}'].median():+.3g} |")
    lines.append("")
    gains = [(label, m) for label, m in HEAD_TO_HEAD if f"gain_{m}" in table]
    if gains:
        lines += [
            "## Composite against conventional, metric by metric",
            "",
            f"Share of scenarios where the composite law is lower by at least {MARGIN:.0%}, and the median of "
            "(conventional - composite)/conventional (positive: composite better).",
            "",
            "| metric | composite better in | median gain | 10 % - 90 % of gains |",
            "|---|---|---|---|",
        ]
        for label, metric in gains:
            g = table[f"gain_{metric}"].dropna()
            k, n = int((g > MARGIN).sum()), len(g)
            lo, hi = wilson(k, n)
            lines.append(
                f"| {label} | {k}/{n} = {k / max(n, 1):.1%} ({lo:.1%} - {hi:.1%}) | {g.median():+.2%} | "
                f"{g.quantile(0.1):+.2%} to {g.quantile(0.9):+.2%} |"
            )
        lines.append("")
    lines += _conditions(table, grid, gains)
    lines += _influences(ranked if ranked is not None else influences(table, grid))
    if figure_names:
        lines += ["## Figures", ""] + [f"![{name}]({name})" for name in figure_names] + [""]
    return "\n".join(lines).rstrip() + "\n"


def _conditions(table: pd.DataFrame, grid: Grid, gains: list[tuple[str, str]]) -> list[str]:
    lines = ["## Conditions: share holding by axis value", ""]
    keys = [k for k in CLAIM_KEYS if table[f"claim_{k}"].isin([HOLDS, FAILS]).any()]
    header = (
        "| axis | value | scenarios | "
        + " | ".join(keys)
        + "".join(f" | composite better: {m}" for _, m in gains)
        + " |"
    )
    lines += [header, "|" + "---|" * (3 + len(keys) + len(gains))]
    for axis in grid.columns:
        groups = _bins(table[axis])
        if groups.nunique() < 2:
            continue
        for value, part in table.groupby(groups, sort=True, observed=True):
            cells = []
            for k in keys:
                _, holds, n = _share_line(part[f"claim_{k}"])
                cells.append(f"{holds / n:.0%}" if n else "-")
            for _, m in gains:
                g = part[f"gain_{m}"].dropna()
                cells.append(f"{(g > MARGIN).mean():.0%} (median {g.median():+.1%})" if len(g) else "-")
            lines.append(f"| `{axis}` | {_shown(value)} | {len(part)} | " + " | ".join(cells) + " |")
    return [*lines, ""]


def _influences(by_claim: Influences) -> list[str]:
    lines = ["## What decides each claim (most influential axes first)", ""]
    for key in CLAIM_KEYS:
        ranked, method = by_claim[key]
        if not ranked:
            lines.append(f"- **{key}**: {method}")
            continue
        top = ", ".join(
            f"`{r.axis}` (S1 {r.s1:.2f}, rho {r.spearman:+.2f})"
            if math.isfinite(r.s1)
            else f"`{r.axis}` (rho {r.spearman:+.2f})"
            for r in ranked[:4]
        )
        lines.append(f"- **{key}** ({method}): {top}")
    return [*lines, ""]


def write_report(parquet: Path, grid: Grid, out: Path) -> Path:
    """summary.md and the figures into ``out``; returns the summary's path."""
    metric_columns = sorted({m for _, m in HEAD_TO_HEAD} | set(figures.DISTRIBUTIONS))
    rows = pd.read_parquet(parquet)
    rows = rows[[c for c in rows.columns if c in {"scenario", "controller", *grid.columns, *metric_columns}
                 or c.startswith(("claim_", "margin_"))]]  # fmt: skip
    table = scenario_table(rows, grid)
    ranked = influences(table, grid)
    names = figures.write_figures(rows, table, grid, out, ranked)
    path = out / "summary.md"
    tmp = path.with_suffix(".md.tmp")
    tmp.write_text(render(table, grid, names, ranked), encoding="utf-8")
    tmp.replace(path)
    return path


__all__ = ["HEAD_TO_HEAD", "influences", "render", "scenario_table", "wilson", "write_report"]
