"""Which parameters decide a claim: sensitivity of its margin to each axis, with SALib.

SALib's RBD-FAST (``SALib.analyze.rbd_fast``) estimates first-order Sobol indices from any given
sample (it orders the scenarios along each input and reads the output's spectrum), so it suits a
Cartesian grid as well as Monte Carlo, Latin hypercube or Sobol points: the inputs are the
scenarios' axis values (a categorical axis by its value's rank), the output the claim's margin.
Beside it, the Spearman rank correlation (scipy) gives the direction.  Where SALib cannot estimate
(too few scenarios) the ranking is by |Spearman| alone, and says so.
"""

from __future__ import annotations

import contextlib
import io
import math
import warnings
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pandas as pd
from scipy import stats


@dataclass(frozen=True)
class Influence:
    """One axis's influence on one claim's margin."""

    axis: str
    s1: float  #: first-order Sobol index, RBD-FAST estimate (SALib); nan when not estimated
    spearman: float  #: Spearman rank correlation of the axis with the margin

    @property
    def score(self) -> float:
        """What the ranking sorts by: S1 where SALib gave one, else |Spearman|."""
        return self.s1 if math.isfinite(self.s1) else abs(self.spearman)


def encode(column: pd.Series) -> npt.NDArray[np.float64]:
    """Axis values as numbers: numeric as they are, anything else by the rank of its sorted distinct values."""
    if pd.api.types.is_numeric_dtype(column) and not pd.api.types.is_bool_dtype(column):
        return np.asarray(column.to_numpy(dtype=np.float64), dtype=np.float64)
    codes = {v: i for i, v in enumerate(sorted(column.astype(str).unique()))}
    return np.asarray(column.astype(str).map(codes).to_numpy(dtype=np.float64), dtype=np.float64)


def rank(scenarios: pd.DataFrame, axes: list[str], margin: str, seed: int = 0) -> tuple[list[Influence], str]:
    """Influences of ``axes`` on the column ``margin`` of ``scenarios``, most influential first, and the method."""
    frame = scenarios[[*axes, margin]].dropna(subset=[margin])
    varying = [a for a in axes if frame[a].nunique() > 1]
    if len(frame) < 8 or not varying or frame[margin].nunique() < 2:
        return [], "not enough scenarios"
    X = np.column_stack([encode(frame[a]) for a in varying])
    y = frame[margin].to_numpy(dtype=np.float64)
    s1 = {a: math.nan for a in varying}
    method = "first-order Sobol indices S1 by RBD-FAST (SALib), Spearman rho for the direction"
    try:
        from SALib.analyze import rbd_fast

        problem = {
            "num_vars": len(varying),
            "names": varying,
            "bounds": [[float(X[:, i].min()), float(X[:, i].max())] for i in range(len(varying))],
        }
        with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
            warnings.simplefilter("ignore")
            result = rbd_fast.analyze(problem, X, y, M=max(1, min(10, len(y) // 8)), seed=seed)
        s1 = {a: float(v) for a, v in zip(varying, result["S1"], strict=True)}
    except Exception as exc:  # SALib refuses small or degenerate samples: rank by correlation instead
        method = f"|Spearman| rank correlation (SALib RBD-FAST not estimable here: {type(exc).__name__})"
    out = []
    for i, a in enumerate(varying):
        rho = stats.spearmanr(X[:, i], y).statistic
        out.append(Influence(a, s1[a], float(rho) if np.isfinite(rho) else 0.0))
    return sorted(out, key=lambda inf: -inf.score), method
