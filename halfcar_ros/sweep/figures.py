"""The figures of a sweep's summary (PNG beside summary.md).

* ``claims_share.png``: each claim's share of holding with its Wilson 95 % interval;
* ``margin_map_<claim>.png``: the claim's median margin over pairs of axes (its most influential
  first), diverging colours centred on 0 (blue: holds, red: does not);
* ``metric_distributions.png``: distributions of the claims' key metrics per controller;
* ``influence.png``: the most influential axes per claim (S1 by SALib's RBD-FAST, or |Spearman|).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from halfcar_ros.analysis.claims import FAILS, HOLDS
from halfcar_ros.sweep.grid import Grid
from halfcar_ros.sweep.influence import Influence
from halfcar_ros.sweep.results import CLAIM_KEYS

#: metric columns whose distributions are drawn per controller: (column, label)
DISTRIBUTIONS: dict[str, str] = {
    "body_acc_weighted_rms": "a_w [m/s²]",
    "body_acc_peak": "peak heave acc. [m/s²]",
    "pitch_acc_rms": "RMS pitch acc. [rad/s²]",
    "energy_act_consumed": "consumed energy [J]",
    "tyre_load_ratio_peak_front": "peak tyre-load ratio, front",
    "estimate_M_rel_error": "final (M̂ - M)/M",
}
COLOURS = {"passive": "#7f7f7f", "conventional": "#1f77b4", "composite": "#d62728"}
MAX_PAIRS = 6


def _wilson(k: int, n: int) -> tuple[float, float]:
    from halfcar_ros.sweep.report import wilson

    return wilson(k, n)


def _shares(table: pd.DataFrame, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(8, 3.6))
    for i, key in enumerate(CLAIM_KEYS):
        v = table[f"claim_{key}"]
        n = int(v.isin([HOLDS, FAILS]).sum())
        k = int((v == HOLDS).sum())
        if n == 0:
            ax.text(i, 0.5, "not decided", ha="center", rotation=90, color="0.4")
            continue
        lo, hi = _wilson(k, n)
        ax.bar(i, k / n, color="#4c72b0")
        ax.errorbar(i, k / n, yerr=[[max(0.0, k / n - lo)], [max(0.0, hi - k / n)]], color="black", capsize=5)
        ax.text(i, min(1.0, hi) + 0.02, f"{k / n:.0%}\n(n={n})", ha="center", fontsize=8)
    ax.set_xticks(range(len(CLAIM_KEYS)), CLAIM_KEYS)
    ax.set_ylim(0, 1.18)
    ax.set_ylabel("share of scenarios where it holds")
    ax.set_title("Each claim: share of scenarios where it holds, with the Wilson 95 % interval", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _groups(column: pd.Series) -> pd.Series:
    if column.nunique() <= 8 or not pd.api.types.is_numeric_dtype(column):
        return column
    return pd.qcut(column, 5, duplicates="drop").apply(lambda iv: iv.mid).astype(float)


def _margin_map(table: pd.DataFrame, key: str, axes: list[str], path: Path) -> bool:
    pairs = list(itertools.combinations(axes, 2))[:MAX_PAIRS]
    margin = table[f"margin_{key}"]
    if not pairs or margin.notna().sum() == 0:
        return False
    cols = min(3, len(pairs))
    rows = math.ceil(len(pairs) / cols)
    fig, grid_axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 3.8 * rows), squeeze=False)
    limit = float(np.nanpercentile(np.abs(margin), 95)) or 1.0
    image = None
    for ax, (x, y) in zip(grid_axes.flat, pairs, strict=False):
        cell = pd.DataFrame({"x": _groups(table[x]), "y": _groups(table[y]), "m": margin})
        pivot = cell.groupby(["y", "x"], observed=True)["m"].median().unstack("x")
        image = ax.imshow(pivot.to_numpy(dtype=float), cmap="RdBu", vmin=-limit, vmax=limit, aspect="auto",
                          origin="lower")  # fmt: skip
        ax.set_xticks(range(pivot.shape[1]), [f"{v:.3g}" if isinstance(v, float) else str(v) for v in pivot.columns],
                      rotation=45, fontsize=7, ha="right")  # fmt: skip
        ax.set_yticks(range(pivot.shape[0]), [f"{v:.3g}" if isinstance(v, float) else str(v) for v in pivot.index],
                      fontsize=7)  # fmt: skip
        ax.set_xlabel(x, fontsize=8)
        ax.set_ylabel(y, fontsize=8)
    for ax in list(grid_axes.flat)[len(pairs) :]:
        ax.axis("off")
    if image is not None:
        fig.colorbar(image, ax=grid_axes.ravel().tolist(), shrink=0.8, label=f"median margin of '{key}' (> 0: holds)")
    fig.suptitle(f"Claim '{key}': median margin over pairs of axes (blue holds, red does not)", fontsize=10)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return True


def _distributions(rows: pd.DataFrame, controllers: tuple[str, ...], path: Path) -> bool:
    present = [m for m in DISTRIBUTIONS if m in rows and rows[m].notna().any()]
    if not present:
        return False
    cols = 3
    fig, axes = plt.subplots(math.ceil(len(present) / cols), cols, figsize=(13, 3.4 * math.ceil(len(present) / cols)),
                             squeeze=False)  # fmt: skip
    for ax, metric in zip(axes.flat, present, strict=False):
        data = [rows.loc[rows["controller"] == c, metric].dropna().to_numpy() for c in controllers]
        keep = [(c, d) for c, d in zip(controllers, data, strict=True) if d.size]
        if not keep:
            continue
        parts = ax.violinplot([d for _, d in keep], showmedians=True)
        for body, (c, _) in zip(parts["bodies"], keep, strict=True):  # type: ignore[arg-type]
            body.set_facecolor(COLOURS.get(c, "#2ca02c"))
        ax.set_xticks(range(1, len(keep) + 1), [c for c, _ in keep], fontsize=8)
        ax.set_title(DISTRIBUTIONS[metric], fontsize=9)
        ax.grid(True, axis="y", color="0.9")
    for ax in list(axes.flat)[len(present) :]:
        ax.axis("off")
    fig.suptitle("Metric distributions per controller over the sweep's scenarios", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return True


def _influence(influences: Mapping[str, tuple[list[Influence], str]], path: Path) -> bool:
    ranked = {k: v[0] for k, v in influences.items() if v[0]}
    if not ranked:
        return False
    fig, grid_axes = plt.subplots(1, len(ranked), figsize=(3.6 * len(ranked), 3.6), squeeze=False)
    for ax, (key, infl) in zip(grid_axes[0], ranked.items(), strict=True):
        top = infl[:6][::-1]
        ax.barh([i.axis for i in top], [i.score for i in top], color="#55a868")
        ax.set_title(key, fontsize=9)
        ax.tick_params(labelsize=7)
    fig.suptitle("Most influential axes per claim (S1 by SALib RBD-FAST; |Spearman| where not estimable)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return True


def write_figures(
    rows: pd.DataFrame,
    table: pd.DataFrame,
    grid: Grid,
    out: Path,
    influences: Mapping[str, tuple[list[Influence], str]],
) -> list[str]:
    """Every figure into ``out`` (``influences``: :func:`halfcar_ros.sweep.influence.rank` per claim key);
    returns the file names written."""
    names = ["claims_share.png"]
    _shares(table, out / names[0])
    axes = [c for c in grid.columns if table[c].nunique() > 1]
    for key in CLAIM_KEYS:
        ranked = [i.axis for i in influences[key][0]] or axes
        order = ranked + [a for a in axes if a not in ranked]
        if _margin_map(table, key, order[:4], out / f"margin_map_{key}.png"):
            names.append(f"margin_map_{key}.png")
    if _distributions(rows, grid.controllers, out / "metric_distributions.png"):
        names.append("metric_distributions.png")
    if _influence(influences, out / "influence.png"):
        names.append("influence.png")
    return names
