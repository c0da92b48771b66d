"""The seed paper's abstract, claim by claim, checked against the metrics of the runs.

Five claims (ride, smooth, road holding, power, estimates), each with a decision rule that
``claims.md`` states next to the numbers that decide it; the list and the rules are in
doc/recording-and-analysis.md.  "A lower than B" means lower by at least :data:`MARGIN` (1 %) of B,
so that two runs that agree to round-off do not count as one being better.  Runs are grouped into
scenarios (same vehicle, initial state, road and timing) and each scenario is judged on its own; a
claim whose runs are missing is "not decided".

Each claim also has a *margin* (:attr:`Claim.margin`): the smallest of its checks' margins, where a
"lower" check's margin is ``(b - a)/|b| - MARGIN``, the road-holding check's ``1 - |F_t|/F_0`` and
the estimate check's ``ESTIMATE_BAND - |error|``: positive exactly where the claim holds, and a
measure of by how much (the sweeps map it).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from halfcar_ros.analysis.runs import Run
from halfcar_ros.core.metrics import Metric
from halfcar_ros.core.params import PAPER_ALGORITHMS

#: Relative margin by which "lower" must be lower.
MARGIN = 0.01
#: Convergence band of the parameter estimates (relative error).
ESTIMATE_BAND = 0.02

HOLDS = "holds"
FAILS = "does not hold"
UNDECIDED = "not decided"

Metrics = Mapping[str, Metric]


@dataclass
class Claim:
    """One claim of the abstract, its rule, verdict and evidence in one scenario."""

    key: str
    statement: str
    rule: str
    verdict: str = UNDECIDED
    rows: list[tuple[str, str, dict[str, float]]] = field(default_factory=list)  # (quantity, unit, run -> value)
    checks: list[tuple[str, bool]] = field(default_factory=list)  # (comparison text, passed)
    notes: list[str] = field(default_factory=list)
    #: per check, by how much it passed (> 0) or failed (<= 0), in the check's own relative units
    margins: list[float] = field(default_factory=list)

    @property
    def margin(self) -> float:
        """The smallest check margin: > 0 where every check passes; nan if undecided or a number is missing."""
        if self.verdict == UNDECIDED or not self.margins:
            return math.nan
        return min(self.margins) if all(math.isfinite(m) for m in self.margins) else math.nan

    def as_dict(self) -> dict[str, object]:
        return {
            "key": self.key,
            "statement": self.statement,
            "rule": self.rule,
            "verdict": self.verdict,
            "checks": [{"comparison": text, "passed": ok} for text, ok in self.checks],
            "notes": list(self.notes),
        }


STATEMENTS: tuple[tuple[str, str, str], ...] = (
    (
        "ride",
        "Both adaptive laws give better ride comfort and pitch than the passive suspension.",
        "each adaptive run (conventional, composite) has a lower a_w (ISO 2631-1 W_k weighted heave "
        "acceleration), RMS pitch acceleration and RMS pitch angle than the passive run",
    ),
    (
        "smooth",
        "The composite law is smoother, with lower peaks, than the conventional law.",
        "composite has a lower peak heave acceleration, peak pitch acceleration, RMS heave jerk and RMS "
        "pitch jerk than conventional",
    ),
    (
        "road_holding",
        "Both adaptive laws keep road holding (driving safety) under the road excitation.",
        "for conventional and composite, the peak dynamic tyre-load ratio |F_t|/F_0 is below 1 at the "
        "front and the rear axle",
    ),
    (
        "power",
        "The composite law consumes less power than the conventional law.",
        "composite has a lower consumed actuator energy int max(P_act, 0) dt than conventional",
    ),
    (
        "estimates",
        "The composite law's parameter estimates converge.",
        f"the composite run's final mass and inertia estimates are within {ESTIMATE_BAND:.0%} of the plant's truth",
    ),
)


def _value(metrics: Metrics, name: str) -> float:
    entry = metrics.get(name)
    return float(entry["value"]) if entry is not None else math.nan


def _lower(a: float, b: float) -> bool:
    """``a`` lower than ``b`` by at least the margin (nan compares false)."""
    return bool(a < b - MARGIN * abs(b))


def _fmt(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{x:.4g}"


def scenario_key(run: Run) -> str:
    """Runs with the same key are compared with each other (controller settings excluded).

    The timing mode is part of the scenario: a realtime loop applies each command one period later
    than a lockstep one, which alone changes the ride metrics (doc/design.md).
    """
    flat = {
        k: v
        for k, v in run.params.flat().items()
        if not k.startswith("controller.") and k not in ("sim.lockstep_timeout", "sim.command_timeout")
    }
    return json.dumps(flat, sort_keys=True, default=str)


def scenario_label(runs: Sequence[Run]) -> str:
    p = runs[0].params
    road = p.road
    if road.type == "sine":
        what = f"sine road {road.sine_amplitude:g} m at {road.sine_frequency:g} Hz"
    elif road.type == "bump":
        what = f"bump {road.bump_height:g} m x {road.bump_length:g} m"
    elif road.type == "iso8608":
        what = f"ISO 8608 class {road.iso_class} (seed {road.iso_seed})"
    else:
        what = f"{road.type} road"
    return (
        f"{what}, V = {road.speed:g} m/s, z_c(0) = {p.initial.z_c:g} m, phi(0) = {p.initial.phi:g} rad, "
        f"{p.sim.duration:g} s at {p.sim.rate_hz:g} Hz, {p.sim.mode}"
    )


def group_scenarios(runs: Sequence[Run]) -> list[list[Run]]:
    groups: dict[str, list[Run]] = {}
    for run in runs:
        groups.setdefault(scenario_key(run), []).append(run)
    return list(groups.values())


def evaluate(runs: Sequence[Run], metrics: Mapping[str, Metrics]) -> list[Claim]:
    """The five claims in one scenario (``runs`` of one group; ``metrics`` by run name).

    The claims are about the seed paper's laws (passive, conventional, composite).  Any other run
    (skyhook, an external controller, an unknown one) is shown beside them in every table, under
    its run name, and never judged.
    """
    by_controller: dict[str, Run] = {}
    duplicates: list[str] = []
    shown = {run.name: run for run in runs if run.controller not in PAPER_ALGORITHMS}
    for run in runs:
        if run.name in shown:
            continue
        if run.controller in by_controller:
            duplicates.append(run.name)
        else:
            by_controller[run.controller] = run
    claims = [Claim(key, statement, rule) for key, statement, rule in STATEMENTS]
    if duplicates:
        for claim in claims:
            claim.notes.append(
                f"several runs of one controller; compared the first of each, not {', '.join(duplicates)}"
            )

    def m(controller: str, name: str) -> float:
        run = by_controller.get(controller) or shown.get(controller)
        return _value(metrics[run.name], name) if run is not None else math.nan

    def row(claim: Claim, quantity: str, unit: str, name: str, controllers: Sequence[str]) -> None:
        claim.rows.append(
            (quantity, unit, {c: m(c, name) for c in [*controllers, *shown] if c in by_controller or c in shown})
        )

    def compare(claim: Claim, quantity: str, unit: str, name: str, a: str, b: str) -> None:
        va, vb = m(a, name), m(b, name)
        ok = _lower(va, vb)
        claim.margins.append((vb - va) / abs(vb) - MARGIN if vb != 0 else math.nan)
        u = f" {unit}" if unit else ""
        change = f" ({(va - vb) / abs(vb):+.1%})" if math.isfinite(va) and math.isfinite(vb) and vb != 0 else ""
        claim.checks.append((f"{quantity}: {a} {_fmt(va)}{u} {'<' if ok else 'not <'} {b} {_fmt(vb)}{u}{change}", ok))

    def decide(claim: Claim, needed: Sequence[str]) -> None:
        missing = [c for c in needed if c not in by_controller]
        if missing:
            claim.verdict = UNDECIDED
            claim.notes.append(f"needs a {' and a '.join(missing)} run in this scenario")
            return
        involved = {c for c in needed} | {c for _quantity, _unit, values in claim.rows for c in values}
        degraded = [by_controller[c] for c in sorted(involved) if c in by_controller and by_controller[c].degraded]
        if degraded:
            claim.verdict = UNDECIDED
            for run in degraded:
                claim.notes.append(f"{run.name} is a degraded realtime run: {'; '.join(run.degraded)}")
            return
        claim.verdict = HOLDS if claim.checks and all(ok for _, ok in claim.checks) else FAILS

    adaptive = [c for c in ("conventional", "composite") if c in by_controller]
    everyone = [c for c in ("passive", "conventional", "composite") if c in by_controller]

    ride, smooth, holding, power, estimates = claims
    # 1. ride comfort and pitch vs passive
    ride_metrics = (
        ("a_w heave", "m/s^2", "body_acc_weighted_rms"),
        ("RMS pitch acceleration", "rad/s^2", "pitch_acc_rms"),
        ("RMS pitch angle", "rad", "pitch_rms"),
    )
    for quantity, unit, name in ride_metrics:
        row(ride, quantity, unit, name, everyone)
    row(ride, "RMS heave acceleration", "m/s^2", "body_acc_rms", everyone)
    if "passive" in by_controller:
        for c in adaptive:
            for quantity, unit, name in ride_metrics:
                compare(ride, quantity, unit, name, c, "passive")
    decide(ride, ["passive"] + ([] if adaptive else ["conventional or composite"]))

    # 2. composite smoother, lower peaks than conventional
    pair = [c for c in ("conventional", "composite") if c in by_controller]
    smooth_metrics = (
        ("peak heave acceleration", "m/s^2", "body_acc_peak"),
        ("peak pitch acceleration", "rad/s^2", "pitch_acc_peak"),
        ("RMS heave jerk", "m/s^3", "body_jerk_rms"),
        ("RMS pitch jerk", "rad/s^3", "pitch_jerk_rms"),
    )
    for quantity, unit, name in smooth_metrics:
        row(smooth, quantity, unit, name, pair)
    for quantity, unit, name in (
        ("RMS heave acceleration for t >= T_r (info)", "m/s^2", "body_acc_rms_after_ref"),
        ("RMS pitch acceleration for t >= T_r (info)", "rad/s^2", "pitch_acc_rms_after_ref"),
        ("peak front travel (info)", "m", "travel_peak_front"),
        ("peak rear travel (info)", "m", "travel_peak_rear"),
        ("peak u_f (info)", "N", "u_peak_front"),
        ("peak u_r (info)", "N", "u_peak_rear"),
    ):
        row(smooth, quantity, unit, name, pair)
    for quantity, unit, name in smooth_metrics:
        compare(smooth, quantity, unit, name, "composite", "conventional")
    decide(smooth, ["conventional", "composite"])

    # 3. road holding
    for c in adaptive:
        for axle in ("front", "rear"):
            v = m(c, f"tyre_load_ratio_peak_{axle}")
            ok = bool(v < 1.0)
            holding.margins.append(1.0 - v)
            holding.checks.append((f"{c} {axle} peak |F_t|/F_0 = {_fmt(v)} {'<' if ok else 'not <'} 1", ok))
    for axle in ("front", "rear"):
        row(holding, f"peak tyre-load ratio, {axle}", "", f"tyre_load_ratio_peak_{axle}", everyone)
    for axle in ("front", "rear"):
        row(holding, f"peak travel / limit, {axle} (info)", "", f"travel_peak_ratio_{axle}", everyone)
    decide(holding, [] if adaptive else ["conventional or composite"])
    if len(adaptive) < 2 and adaptive:
        holding.notes.append(f"only {adaptive[0]} was run; the claim is about both adaptive laws")
        if holding.verdict == HOLDS:
            holding.verdict = UNDECIDED

    # 4. power
    row(power, "consumed actuator energy", "J", "energy_act_consumed", everyone)
    row(power, "net actuator energy (info)", "J", "energy_act_net", everyone)
    row(power, "regenerable actuator energy (info)", "J", "energy_act_regen", everyone)
    row(power, "int (u_f^2 + u_r^2) dt (info)", "N^2 s", "u_sq_integral", everyone)
    row(power, "seed formula avg power, front (info)", "W", "power_paper_avg_front", everyone)
    row(power, "seed formula avg power, rear (info)", "W", "power_paper_avg_rear", everyone)
    compare(power, "consumed actuator energy", "J", "energy_act_consumed", "composite", "conventional")
    decide(power, ["conventional", "composite"])

    # 5. estimates converge
    for quantity, unit, name in (
        ("final M_hat", "kg", "estimate_M_final"),
        ("final I_hat", "kg m^2", "estimate_I_final"),
        ("final relative error of M_hat", "", "estimate_M_rel_error"),
        ("final relative error of I_hat", "", "estimate_I_rel_error"),
        ("time to stay within 2 % (M)", "s", "estimate_M_converge_time"),
        ("time to stay within 2 % (I)", "s", "estimate_I_converge_time"),
    ):
        row(estimates, quantity, unit, name, pair)
    if "composite" in by_controller:
        run = by_controller["composite"]
        veh = run.params.vehicle
        truth = f"truth: M = {veh.M + veh.payload_dM:g} kg, I = {veh.I + veh.payload_dI:g} kg m^2"
        if veh.has_payload_step:
            truth += f" (after the payload step at {veh.payload_t:g} s; before it {veh.M:g} kg, {veh.I:g} kg m^2)"
        estimates.notes.append(truth)
        for label in ("M", "I"):
            err = m("composite", f"estimate_{label}_rel_error")
            ok = bool(abs(err) <= ESTIMATE_BAND)
            estimates.margins.append(ESTIMATE_BAND - abs(err))
            estimates.checks.append(
                (
                    f"composite |{label}_hat - {label}|/{label} = {_fmt(abs(err))} "
                    f"{'<=' if ok else '>'} {ESTIMATE_BAND}",
                    ok,
                )
            )
    decide(estimates, ["composite"])
    if shown:
        beside = ", ".join(f"{name} (controller {run.controller})" for name, run in shown.items())
        for claim in claims:
            claim.notes.append(f"shown beside them, not judged: {beside}; the claims are about the seed paper's laws")
    return claims


def render_markdown(scenarios: Sequence[tuple[str, Sequence[Run], Sequence[Claim]]]) -> str:
    """``claims.md``: per scenario, per claim: verdict, rule, the comparisons and the numbers."""
    lines = [
        "# The paper's claims, checked",
        "",
        "Each claim of the abstract of Su, Lin & Liu (2021), judged on the runs analysed here. "
        f'Decision rule common to all: "A lower than B" means lower by at least {MARGIN:.0%} of B '
        "(runs that agree to round-off are not better than each other); any missing number counts as a failed "
        "comparison. Rows marked (info) are shown but do not decide.",
        "",
    ]
    for label, runs, claims in scenarios:
        lines += [f"## Scenario: {label}", "", "Runs: " + ", ".join(f"`{r.name}` ({r.source})" for r in runs), ""]
        for i, claim in enumerate(claims, 1):
            lines += [
                f"### {i}. {claim.statement} — **{claim.verdict}**",
                "",
                f"Decision rule: {claim.rule}.",
                "",
            ]
            for text, ok in claim.checks:
                lines.append(f"- [{'x' if ok else ' '}] {text}")
            if claim.checks:
                lines.append("")
            present = [c for _quantity, _unit, values in claim.rows for c in values]
            controllers = [c for c in PAPER_ALGORITHMS if c in present]
            controllers += [c for c in dict.fromkeys(present) if c not in PAPER_ALGORITHMS]
            if claim.rows and controllers:
                lines.append("| quantity | unit | " + " | ".join(controllers) + " |")
                lines.append("|---|---|" + "---|" * len(controllers))
                for quantity, unit, values in claim.rows:
                    cells = [_fmt(values[c]) if c in values else "-" for c in controllers]
                    lines.append(f"| {quantity} | {unit} | " + " | ".join(cells) + " |")
                lines.append("")
            for note in claim.notes:
                lines.append(f"Note: {note}.")
            if claim.notes:
                lines.append("")
    return "\n".join(lines).rstrip() + "\n"
