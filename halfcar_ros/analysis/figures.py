"""The paper's figures (Figs. 2-16 of the seed) with every run overlaid, plus energy and estimates.

Each figure is a PNG of one or two stacked panels sharing the time axis.  Colours follow the
controller (passive grey, conventional orange, composite blue; other runs, skyhook and external
controllers among them, take the next colours), limits are dashed black lines, payload steps and
live parameter changes vertical lines.  Power and energies are computed from the state with
:func:`halfcar_ros.core.power.power_arrays` (the same formulas as the recorded ``/halfcar/power``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import numpy.typing as npt

from halfcar_ros.analysis.live_changes import mark_changes
from halfcar_ros.analysis.runs import Run
from halfcar_ros.core.energy_balance import energy_balance
from halfcar_ros.core.power import power_arrays
from halfcar_ros.topics import CONTROLLER_STATE, STATE

Array = npt.NDArray[np.float64]
Series = Callable[[Run], "tuple[Array, Array] | None"]

COLOURS = {"passive": "#7f7f7f", "conventional": "#ff7f0e", "composite": "#1f77b4"}
#: (line style, width): conventional wide and solid, composite narrow and dashed on top of it, so that
#: the two stay distinguishable where they nearly coincide.
STYLES: dict[str, tuple[object, float]] = {
    "passive": ((0, (1.5, 1.2)), 1.1),
    "conventional": ("-", 2.2),
    "composite": ((0, (5, 2)), 1.3),
}
OTHER = ("#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#17becf")


@dataclass(frozen=True)
class Panel:
    ylabel: str
    series: Series
    limits: Callable[[Run], Sequence[float]] | None = None
    limit_label: str = ""
    legend: str = "upper right"
    reference: Series | None = None  # drawn once (from the first run that has it), thin, labelled
    reference_label: str = ""


def _state(name: str, scale: float = 1.0) -> Series:
    def get(run: Run) -> tuple[Array, Array] | None:
        st = run.topics.get(STATE.name)
        if not st or name not in st:
            return None
        return st["t"], st[name] * scale

    return get


def _cs(name: str, scale: float = 1.0) -> Series:
    def get(run: Run) -> tuple[Array, Array] | None:
        cs = run.topics.get(CONTROLLER_STATE.name)
        if not cs or name not in cs or cs[name].size == 0:
            return None
        return cs["t"], cs[name] * scale

    return get


def _adaptive_cs(name: str) -> Series:
    """A controller-state field of runs that estimate: the adaptive laws, and any external controller publishing it."""
    inner = _cs(name)

    def get(run: Run) -> tuple[Array, Array] | None:
        return None if run.controller in ("passive", "skyhook") else inner(run)

    return get


def _tyre(side: str) -> Series:
    def get(run: Run) -> tuple[Array, Array] | None:
        st = run.topics.get(STATE.name)
        if not st:
            return None
        v = run.params.vehicle
        static = v.static_tyre_load_front if side == "f" else v.static_tyre_load_rear
        return st["t"], st[f"F_t{side}"] / static

    return get


_POWER_CACHE: dict[int, dict[str, Array]] = {}


def _power(run: Run) -> dict[str, Array]:
    key = id(run)
    if key not in _POWER_CACHE:
        _POWER_CACHE[key] = power_arrays(run.topics[STATE.name], run.params)
    return _POWER_CACHE[key]


def _pw(name: str, scale: float = 1.0, other: str | None = None) -> Series:
    def get(run: Run) -> tuple[Array, Array] | None:
        if STATE.name not in run.topics:
            return None
        pw = _power(run)
        y = pw[name] if other is None else pw[name] + pw[other]
        return pw["t"], y * scale

    return get


def _sym(value: Callable[[Run], float]) -> Callable[[Run], Sequence[float]]:
    return lambda run: (value(run), -value(run))


#: (file name, title, panels): the paper's set, then energy and estimates.
FIGURES: tuple[tuple[str, str, tuple[Panel, ...]], ...] = (
    (
        "body.png",
        "Body heave: displacement and acceleration (seed Figs. 2-3)",
        (Panel("z_c [mm]", _state("z_c", 1e3)), Panel("z_c'' [m/s²]", _state("z_c_ddot"))),
    ),
    (
        "pitch.png",
        "Body pitch: angle and angular acceleration (seed Figs. 4-5)",
        (Panel("φ [mrad]", _state("phi", 1e3)), Panel("φ'' [rad/s²]", _state("phi_ddot"))),
    ),
    (
        "unsprung.png",
        "Unsprung mass displacement (seed Figs. 6-7)",
        (
            Panel("front z_f [mm]", _state("z_f", 1e3), reference=_state("z_rf", 1e3), reference_label="road z_rf"),
            Panel("rear z_r [mm]", _state("z_r", 1e3), reference=_state("z_rr", 1e3), reference_label="road z_rr"),
        ),
    ),
    (
        "travel.png",
        "Suspension travel (extension positive) and its limit (seed Figs. 8-9)",
        (
            Panel("front d_f [mm]", _state("d_f", 1e3), _sym(lambda r: 1e3 * r.params.vehicle.travel_limit), "limit"),
            Panel("rear d_r [mm]", _state("d_r", 1e3), _sym(lambda r: 1e3 * r.params.vehicle.travel_limit), "limit"),
        ),
    ),
    (
        "control.png",
        "Actuator forces as applied, and the actuator limit (seed Figs. 10-11)",
        (
            Panel("front u_f [kN]", _state("u_f", 1e-3), _sym(lambda r: 1e-3 * r.params.vehicle.u_max), "u_max"),
            Panel("rear u_r [kN]", _state("u_r", 1e-3), _sym(lambda r: 1e-3 * r.params.vehicle.u_max), "u_max"),
        ),
    ),
    (
        "tyre_load.png",
        "Dynamic tyre-load ratio F_t / F_0 (positive: unloading); contact kept while |F_t|/F_0 < 1 (seed Figs. 12-13)",
        (
            Panel("front F_tf / F_f0", _tyre("f"), _sym(lambda r: 1.0), "limit ±1"),
            Panel("rear F_tr / F_r0", _tyre("r"), _sym(lambda r: 1.0), "limit ±1"),
        ),
    ),
    (
        "tracking.png",
        "Tracking errors against the finite-time reference (seed Figs. 14-15)",
        (
            Panel("heave e_1 = z_c - z_c,ref [mm]", _cs("e_1", 1e3)),
            Panel("pitch e_3 = φ - φ_ref [mrad]", _cs("e_3", 1e3)),
        ),
    ),
    (
        "power.png",
        "Instantaneous power (seed Fig. 16)",
        (
            Panel("actuator P_act [kW]", _pw("p_act", 1e-3)),
            Panel("seed formula P_f + P_r [kW]", _pw("p_paper_f", 1e-3, "p_paper_r")),
        ),
    ),
    (
        "energy.png",
        "Actuator energy over time: consumed, regenerable and net",
        (
            Panel("consumed ∫max(P,0) [kJ]", _pw("e_consumed", 1e-3)),
            Panel("regenerable ∫max(-P,0) [kJ]", _pw("e_regen", 1e-3)),
            Panel("net ∫P_act [kJ]", _pw("e_act", 1e-3)),
        ),
    ),
    (
        "power_average.png",
        "Running average power (1/t) ∫P dt (seed eqs. 88-89)",
        (
            Panel("actuator P_act, average [kW]", _pw("p_act_avg", 1e-3)),
            Panel("seed formula P_f + P_r, average [kW]", _pw("p_paper_avg_f", 1e-3, "p_paper_avg_r")),
        ),
    ),
    (
        "estimates.png",
        "Parameter estimates against the plant's truth",
        (
            Panel(
                r"mass estimate $\hat{M}$ [kg]",
                _adaptive_cs("M_hat"),
                lambda r: _truths(r.params.vehicle.M, r.params.vehicle.payload_dM, r),
                "truth",
                "center right",
            ),
            Panel(
                r"inertia estimate $\hat{I}$ [kg m²]",
                _adaptive_cs("I_hat"),
                lambda r: _truths(r.params.vehicle.I, r.params.vehicle.payload_dI, r),
                "truth",
                "center right",
            ),
        ),
    ),
)


def payload_step_time(run: Run) -> float | None:
    """Time [s] of the run's payload step (MODEL.md section 3a), or None without one (or after the run)."""
    v = run.params.vehicle
    if not v.has_payload_step:
        return None
    t_p = v.payload_step_index(run.params.sim.dt) * run.params.sim.dt
    return t_p if t_p <= run.params.sim.duration + 1e-9 else None


def _truths(before: float, step: float, run: Run) -> tuple[float, ...]:
    """The plant's truth, and after a payload step within the run the loaded truth too."""
    return (before, before + step) if payload_step_time(run) is not None and step != 0.0 else (before,)


def _mark_payload_steps(ax: Any, runs: Sequence[Run], first_panel: bool) -> None:
    """A dotted vertical line at each distinct payload step time of ``runs``, labelled in the first panel."""
    times = sorted({t for t in (payload_step_time(r) for r in runs) if t is not None})
    for i, t_p in enumerate(times):
        label = "payload step" if first_panel and i == 0 else None
        ax.axvline(t_p, color="#8c564b", linestyle=":", linewidth=1.3, label=label, zorder=1.7)


def _assign_colours(runs: Sequence[Run]) -> dict[str, tuple[str, object, float]]:
    """(colour, line style, width) per run name: by controller, further runs of a controller get new colours."""
    out: dict[str, tuple[str, object, float]] = {}
    used: set[str] = set()
    k = 0
    for run in runs:
        colour = COLOURS.get(run.controller)
        style, width = STYLES.get(run.controller, ("-", 1.3))
        if colour is None or colour in used:
            colour = OTHER[k % len(OTHER)]
            k += 1
            style, width = "-", 1.3
        used.add(colour)
        out[run.name] = (colour, style, width)
    return out


def _figure(path: Path, title: str, panels: Sequence[Panel], runs: Sequence[Run]) -> bool:
    styles = _assign_colours(runs)
    fig, axes = plt.subplots(len(panels), 1, figsize=(10, 3.1 * len(panels) + 0.6), sharex=True, squeeze=False)
    drew_any = False
    for i_panel, (ax, panel) in enumerate(zip(axes[:, 0], panels, strict=True)):
        _mark_payload_steps(ax, runs, i_panel == 0)
        mark_changes(ax, runs, i_panel == 0)
        limits_drawn: set[float] = set()
        drew = False
        plotted: list[Run] = []
        for run in runs:
            data = panel.series(run)
            if data is None:
                continue
            t, y = data
            colour, style, width = styles[run.name]
            ax.plot(t, y, color=colour, linestyle=style, linewidth=width, label=run.name)  # type: ignore[arg-type]
            drew = True
            plotted.append(run)
        if panel.reference is not None:
            for run in plotted:
                ref = panel.reference(run)
                if ref is not None:
                    ax.plot(
                        ref[0],
                        ref[1],
                        color="black",
                        linewidth=0.8,
                        alpha=0.45,
                        label=panel.reference_label,
                        zorder=1.8,
                    )
                    break
        for run in plotted if panel.limits is not None else []:
            assert panel.limits is not None
            for value in panel.limits(run):
                if not math.isfinite(value) or round(value, 12) in limits_drawn:
                    continue
                label = panel.limit_label if not limits_drawn else None
                ax.axhline(value, color="black", linestyle="--", linewidth=0.9, label=label, zorder=1.8)
                limits_drawn.add(round(value, 12))
        if not drew:
            ax.text(0.5, 0.5, "no data in these runs", transform=ax.transAxes, ha="center", va="center", color="0.4")
        drew_any = drew_any or drew
        ax.set_ylabel(panel.ylabel)
        ax.grid(True, color="0.88", linewidth=0.7)
        ax.margins(x=0)
        if drew:
            ax.legend(loc=panel.legend, fontsize=8.5, framealpha=0.9, ncol=4)
            low, high = ax.get_ylim()
            ax.set_ylim(low, high + 0.12 * (high - low))  # headroom for the legend
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(title, fontsize=11.5)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return drew_any


def _energy_balance_figure(path: Path, runs: Sequence[Run]) -> None:
    """Bars per run: where the energy went (MODEL section 3), with the residual printed."""
    terms = (
        ("road work in", "W_road", 1.0, "#2ca02c"),
        ("actuator work in", "W_act", 1.0, "#1f77b4"),
        ("damper dissipation", "W_damp", -1.0, "#d62728"),
        ("tyre damping", "W_tyre_damp", -1.0, "#ff9896"),
    )
    fig, ax = plt.subplots(figsize=(11, 4.4))
    n = len(runs)
    width = 0.8 / (len(terms) + 1)
    x = np.arange(n)
    for j, (label, key, sign, colour) in enumerate(terms):
        values = []
        for run in runs:
            bal = energy_balance(run.topics[STATE.name], run.params.vehicle)
            values.append(sign * bal[key][-1] * 1e-3)
        ax.bar(x + (j - len(terms) / 2) * width, values, width, label=label, color=colour)
    stored = []
    notes = []
    for run in runs:
        bal = energy_balance(run.topics[STATE.name], run.params.vehicle)
        stored.append((bal["E"][-1] - bal["E"][0]) * 1e-3)
        notes.append(
            f"residual {bal['residual'][-1]:.3g} J ({abs(bal['residual'][-1]) / bal['W_gross'][-1]:.1e} of gross)"
        )
    ax.bar(x + (len(terms) / 2) * width, stored, width, label="stored change E(T)-E(0)", color="#9467bd")
    ax.set_xticks(x, [f"{r.name}\n{note}" for r, note in zip(runs, notes, strict=True)], fontsize=8.5)
    ax.axhline(0.0, color="black", linewidth=0.8)
    ax.set_ylabel("energy [kJ] (dissipation negative)")
    ax.grid(True, axis="y", color="0.88")
    ax.legend(fontsize=8.5, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.set_title("Where the energy went: road + actuators = dampers + tyre damping + stored change", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_figures(
    runs: Sequence[Run], out_dir: Path, progress: Callable[[str], None] | None = None, prefix: str = ""
) -> list[Path]:
    """Write every figure for ``runs`` into ``out_dir`` (file names prefixed by ``prefix``); returns the paths."""
    written: list[Path] = []
    total = len(FIGURES) + 1
    for i, (name, title, panels) in enumerate(FIGURES, 1):
        if progress is not None:
            progress(f"figure {i}/{total}: {prefix}{name}")
        path = out_dir / f"{prefix}{name}"
        _figure(path, title, panels, runs)
        written.append(path)
    with_state = [r for r in runs if STATE.name in r.topics]
    if with_state:
        if progress is not None:
            progress(f"figure {total}/{total}: {prefix}energy_balance.png")
        path = out_dir / f"{prefix}energy_balance.png"
        _energy_balance_figure(path, with_state)
        written.append(path)
    _POWER_CACHE.clear()
    return written
