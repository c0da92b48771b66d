"""The analysis of a set of runs: ``metrics.json``, ``metrics.md``, ``claims.md`` and the figures.

:func:`analyze_runs` is the whole job of the ``analyze`` executable once the runs are loaded.  The
``metrics.json`` format is in doc/recording-and-analysis.md.  Figures come in one set per scenario;
with several scenarios the file names are prefixed ``scenario<i>_`` in the order of ``claims``.
Undefined values (``nan``) are written as ``null`` (JSON has no NaN).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path

from halfcar_ros import __version__
from halfcar_ros.analysis.claims import (
    Claim,
    evaluate,
    group_scenarios,
    render_markdown,
    scenario_key,
    scenario_label,
)
from halfcar_ros.analysis.runs import Run, unique_names
from halfcar_ros.core.metrics import Metric, run_metrics

#: Files the analysis writes (``--force`` overwrites exactly these and the figures).
OUTPUT_FILES = ("metrics.json", "metrics.md", "claims.md")


def _json_value(x: float) -> float | None:
    return x if math.isfinite(x) else None


def _fmt(x: float) -> str:
    if not math.isfinite(x):
        return "n/a"
    return f"{x:.4g}"


_GROUPS = (
    (("energy_balance_",), "Energy balance (MODEL section 3): where the energy went"),
    (("energy_", "power_", "u_sq_"), "Actuator power and energy (MODEL section 7)"),
    (("tracking_", "estimate_"), "Tracking and parameter estimates"),
    (("u_",), "Actuators"),
    (("wheel_", "travel_", "tyre_"), "Wheels, suspension travel, road holding"),
    (("body_", "pitch_", "settling_"), "Ride comfort"),
)


def _group(name: str) -> str:
    for prefixes, title in _GROUPS:
        if name.startswith(prefixes):
            return title
    return "Run"


def metrics_markdown(runs: Sequence[Run], metrics: dict[str, dict[str, Metric]]) -> str:
    """``metrics.md``: one table, a row per metric (in groups), a column per run."""
    names: list[str] = []
    for run in runs:
        for key in metrics[run.name]:
            if key not in names:
                names.append(key)
    header = (
        "| metric | unit | "
        + " | ".join(f"`{r.name}`" + (" (DEGRADED)" if r.degraded else "") for r in runs)
        + " | description |"
    )
    lines = [
        "# Metrics",
        "",
        "Runs:",
        "",
        *(
            f"- `{r.name}`: controller {r.controller}, {scenario_label([r])}; from `{r.source}`"
            + (f"; **DEGRADED** ({'; '.join(r.degraded)}): its figures are not its controller's" if r.degraded else "")
            for r in runs
        ),
        "",
        "n/a: undefined (a passive run has no estimates; a signal that never settles has no settling time).",
        "",
        header,
        "|---|---|" + "---:|" * len(runs) + "---|",
    ]
    current = ""
    for name in names:
        group = _group(name)
        if group != current:
            lines.append(f"| **{group}** | |" + " |" * len(runs) + " |")
            current = group
        entry = next(metrics[r.name][name] for r in runs if name in metrics[r.name])
        cells = [_fmt(metrics[r.name][name]["value"]) if name in metrics[r.name] else "-" for r in runs]
        description = entry["description"].replace("|", "\\|")
        lines.append(f"| {name} | {entry['unit']} | " + " | ".join(cells) + f" | {description} |")
    for run in runs:
        for note in run.notes:
            lines.append(f"\nNote ({run.name}): {note}.")
    return "\n".join(lines) + "\n"


_RANK = {"passive": 0, "conventional": 1, "composite": 2, "skyhook": 3}


def ordered(runs: Sequence[Run]) -> list[Run]:
    """Runs grouped by scenario (in order of first appearance): passive, conventional, composite, skyhook,
    then the others (external controllers, unknown ones) within each."""
    first: dict[str, int] = {}
    for run in runs:
        first.setdefault(scenario_key(run), len(first))
    return sorted(runs, key=lambda r: (first[scenario_key(r)], _RANK.get(r.controller, len(_RANK))))


Scenarios = list[tuple[str, list[Run], list[Claim]]]


def analyze_runs(
    runs: Sequence[Run],
    out_dir: Path,
    figures: bool = True,
    progress: Callable[[str], None] | None = None,
) -> dict[str, object]:
    """Compute every metric, judge the claims, write the reports (and figures) into ``out_dir``.

    Returns the ``metrics.json`` document.
    """
    say = progress or (lambda _text: None)
    runs = ordered(runs)
    if len({r.name for r in runs}) < len(runs):
        unique_names(runs)
    out_dir.mkdir(parents=True, exist_ok=True)
    metrics: dict[str, dict[str, Metric]] = {}
    for run in runs:
        say(f"metrics: {run.name}")
        # an external controller's M_hat, I_hat (where it publishes them) are its estimates
        metrics[run.name] = run_metrics(run.topics, run.params, estimates=None if run.builtin else True)
    scenarios: Scenarios = []
    for group in group_scenarios(runs):
        scenarios.append((scenario_label(group), group, evaluate(group, metrics)))
    written_figures = _write_figures(scenarios, out_dir, say) if figures else []
    doc: dict[str, object] = {
        "halfcar_ros_version": __version__,
        "runs": _runs_document(runs, metrics, scenarios),
        "claims": [
            {"scenario": label, "runs": [r.name for r in group], "claims": [c.as_dict() for c in claims]}
            for label, group, claims in scenarios
        ],
        "figures": written_figures,
    }
    say("writing metrics.json, metrics.md, claims.md")
    (out_dir / "metrics.json").write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    (out_dir / "metrics.md").write_text(metrics_markdown(runs, metrics), encoding="utf-8")
    (out_dir / "claims.md").write_text(render_markdown(scenarios), encoding="utf-8")
    return doc


def _write_figures(scenarios: Scenarios, out_dir: Path, say: Callable[[str], None]) -> list[str]:
    """One set of figures per scenario (runs of different scenarios are not overlaid); their file names."""
    from halfcar_ros.analysis.fallback import write_fallback_figures
    from halfcar_ros.analysis.figures import write_figures

    written: list[str] = []
    for i, (_, group, _) in enumerate(scenarios, 1):
        prefix = f"scenario{i}_" if len(scenarios) > 1 else ""
        written += [p.name for p in write_figures(group, out_dir, say, prefix)]
        written += [p.name for p in write_fallback_figures(group, out_dir, prefix)]
    return written


def _runs_document(
    runs: Sequence[Run], metrics: dict[str, dict[str, Metric]], scenarios: Scenarios
) -> dict[str, object]:
    """The ``runs`` part of metrics.json: per run its labels, scenario, parameters, notes and metrics."""
    scenario_of = {run.name: label for label, group, _ in scenarios for run in group}
    return {
        run.name: {
            "source": run.source,
            "controller": run.controller,
            # one of halfcar_ros's laws (else an external controller, or unknown: never judged by a claim)
            "builtin": run.builtin,
            "mode": run.mode,
            "version": run.version,
            "scenario": scenario_of[run.name],
            "road": {k.split(".", 1)[1]: v for k, v in run.params.flat().items() if k.startswith("road.")},
            "params": run.params.flat(),
            "notes": list(run.notes),
            # realtime: why its metrics are not its controller's ([] for a clean run)
            "degraded": list(run.degraded),
            "parameter_changes": list(run.parameter_changes),
            "metrics": {
                name: {"value": _json_value(m["value"]), "unit": m["unit"], "description": m["description"]}
                for name, m in metrics[run.name].items()
            },
        }
        for run in runs
    }
