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


class _Scenario:
    """The runs of one scenario as the claims read them: the first run of each paper law, the others shown."""

    def __init__(self, runs: Sequence[Run], metrics: Mapping[str, Metrics]) -> None:
        self.metrics = metrics
        self.by_controller: dict[str, Run] = {}
        self.duplicates: list[str] = []
        self.shown = {run.name: run for run in runs if run.controller not in PAPER_ALGORITHMS}
        for run in runs:
            if run.name in self.shown:
                continue
            if run.controller in self.by_controller:
                self.duplicates.append(run.name)
            else:
                self.by_controller[run.controller] = run
        self.adaptive = [c for c in ("conventional", "composite") if c in self.by_controller]
        self.everyone = [c for c in ("passive", "conventional", "composite") if c in self.by_controller]

    def m(self, controller: str, name: str) -> float:
        """Metric ``name`` of the run of ``controller`` (a paper law, or a shown run's name); nan if none."""
        run = self.by_controller.get(controller) or self.shown.get(controller)
        return _value(self.metrics[run.name], name) if run is not None else math.nan

    def row(self, claim: Claim, quantity: str, unit: str, name: str, controllers: Sequence[str]) -> None:
        """A table row of ``claim``: ``name`` for ``controllers`` that ran and every shown run."""
        present = [c for c in [*controllers, *self.shown] if c in self.by_controller or c in self.shown]
        claim.rows.append((quantity, unit, {c: self.m(c, name) for c in present}))

    def compare(self, claim: Claim, quantity: str, unit: str, name: str, a: str, b: str) -> None:
        """A check of ``claim``: ``a``'s ``name`` lower than ``b``'s by the margin."""
        va, vb = self.m(a, name), self.m(b, name)
        ok = _lower(va, vb)
        claim.margins.append((vb - va) / abs(vb) - MARGIN if vb != 0 else math.nan)
        u = f" {unit}" if unit else ""
        change = f" ({(va - vb) / abs(vb):+.1%})" if math.isfinite(va) and math.isfinite(vb) and vb != 0 else ""
        claim.checks.append((f"{quantity}: {a} {_fmt(va)}{u} {'<' if ok else 'not <'} {b} {_fmt(vb)}{u}{change}", ok))

    def decide(self, claim: Claim, needed: Sequence[str]) -> None:
        """The verdict: not decided if a needed run is missing or a run involved is degraded, else by the checks."""
        missing = [c for c in needed if c not in self.by_controller]
        if missing:
            claim.verdict = UNDECIDED
            claim.notes.append(f"needs a {' and a '.join(missing)} run in this scenario")
            return
        involved = {c for c in needed} | {c for _quantity, _unit, values in claim.rows for c in values}
        ran = self.by_controller
        degraded = [ran[c] for c in sorted(involved) if c in ran and ran[c].degraded]
        if degraded:
            claim.verdict = UNDECIDED
            for run in degraded:
                claim.notes.append(f"{run.name} is a degraded realtime run: {'; '.join(run.degraded)}")
            return
        claim.verdict = HOLDS if claim.checks and all(ok for _, ok in claim.checks) else FAILS


def evaluate(runs: Sequence[Run], metrics: Mapping[str, Metrics]) -> list[Claim]:
    """The five claims in one scenario (``runs`` of one group; ``metrics`` by run name).

    The claims are about the seed paper's laws (passive, conventional, composite).  Any other run
    (skyhook, an external controller, an unknown one) is shown beside them in every table, under
    its run name, and never judged.
    """
    s = _Scenario(runs, metrics)
    claims = [Claim(key, statement, rule) for key, statement, rule in STATEMENTS]
    if s.duplicates:
        for claim in claims:
            claim.notes.append(
                f"several runs of one controller; compared the first of each, not {', '.join(s.duplicates)}"
            )
    ride, smooth, holding, power, estimates = claims
    _judge_ride(s, ride)
    _judge_smooth(s, smooth)
    _judge_road_holding(s, holding)
    _judge_power(s, power)
    _judge_estimates(s, estimates)
    if s.shown:
        beside = ", ".join(f"{name} (controller {run.controller})" for name, run in s.shown.items())
        for claim in claims:
            claim.notes.append(f"shown beside them, not judged: {beside}; the claims are about the seed paper's laws")
    return claims


def _judge_ride(s: _Scenario, ride: Claim) -> None:
    """Claim 1: ride comfort and pitch of each adaptive law against passive."""
    ride_metrics = (
        ("a_w heave", "m/s^2", "body_acc_weighted_rms"),
        ("RMS pitch acceleration", "rad/s^2", "pitch_acc_rms"),
        ("RMS pitch angle", "rad", "pitch_rms"),
    )
    for quantity, unit, name in ride_metrics:
        s.row(ride, quantity, unit, name, s.everyone)
    s.row(ride, "RMS heave acceleration", "m/s^2", "body_acc_rms", s.everyone)
    if "passive" in s.by_controller:
        for c in s.adaptive:
            for quantity, unit, name in ride_metrics:
                s.compare(ride, quantity, unit, name, c, "passive")
    s.decide(ride, ["passive"] + ([] if s.adaptive else ["conventional or composite"]))


def _judge_smooth(s: _Scenario, smooth: Claim) -> None:
    """Claim 2: composite smoother, with lower peaks, than conventional."""
    smooth_metrics = (
        ("peak heave acceleration", "m/s^2", "body_acc_peak"),
        ("peak pitch acceleration", "rad/s^2", "pitch_acc_peak"),
        ("RMS heave jerk", "m/s^3", "body_jerk_rms"),
        ("RMS pitch jerk", "rad/s^3", "pitch_jerk_rms"),
    )
    for quantity, unit, name in smooth_metrics:
        s.row(smooth, quantity, unit, name, s.adaptive)
    for quantity, unit, name in (
        ("RMS heave acceleration for t >= T_r (info)", "m/s^2", "body_acc_rms_after_ref"),
        ("RMS pitch acceleration for t >= T_r (info)", "rad/s^2", "pitch_acc_rms_after_ref"),
        ("peak front travel (info)", "m", "travel_peak_front"),
        ("peak rear travel (info)", "m", "travel_peak_rear"),
        ("peak u_f (info)", "N", "u_peak_front"),
        ("peak u_r (info)", "N", "u_peak_rear"),
    ):
        s.row(smooth, quantity, unit, name, s.adaptive)
    for quantity, unit, name in smooth_metrics:
        s.compare(smooth, quantity, unit, name, "composite", "conventional")
    s.decide(smooth, ["conventional", "composite"])


def _judge_road_holding(s: _Scenario, holding: Claim) -> None:
    """Claim 3: both adaptive laws keep the peak tyre-load ratio below 1 at both axles."""
    for c in s.adaptive:
        for axle in ("front", "rear"):
            v = s.m(c, f"tyre_load_ratio_peak_{axle}")
            ok = bool(v < 1.0)
            holding.margins.append(1.0 - v)
            holding.checks.append((f"{c} {axle} peak |F_t|/F_0 = {_fmt(v)} {'<' if ok else 'not <'} 1", ok))
    for axle in ("front", "rear"):
        s.row(holding, f"peak tyre-load ratio, {axle}", "", f"tyre_load_ratio_peak_{axle}", s.everyone)
    for axle in ("front", "rear"):
        s.row(holding, f"peak travel / limit, {axle} (info)", "", f"travel_peak_ratio_{axle}", s.everyone)
    s.decide(holding, [] if s.adaptive else ["conventional or composite"])
    if len(s.adaptive) < 2 and s.adaptive:
        holding.notes.append(f"only {s.adaptive[0]} was run; the claim is about both adaptive laws")
        if holding.verdict == HOLDS:
            holding.verdict = UNDECIDED


def _judge_power(s: _Scenario, power: Claim) -> None:
    """Claim 4: composite consumes less actuator energy than conventional."""
    s.row(power, "consumed actuator energy", "J", "energy_act_consumed", s.everyone)
    s.row(power, "net actuator energy (info)", "J", "energy_act_net", s.everyone)
    s.row(power, "regenerable actuator energy (info)", "J", "energy_act_regen", s.everyone)
    s.row(power, "int (u_f^2 + u_r^2) dt (info)", "N^2 s", "u_sq_integral", s.everyone)
    s.row(power, "seed formula avg power, front (info)", "W", "power_paper_avg_front", s.everyone)
    s.row(power, "seed formula avg power, rear (info)", "W", "power_paper_avg_rear", s.everyone)
    s.compare(power, "consumed actuator energy", "J", "energy_act_consumed", "composite", "conventional")
    s.decide(power, ["conventional", "composite"])


def _judge_estimates(s: _Scenario, estimates: Claim) -> None:
    """Claim 5: the composite law's final mass and inertia estimates lie within ESTIMATE_BAND of the truth."""
    for quantity, unit, name in (
        ("final M_hat", "kg", "estimate_M_final"),
        ("final I_hat", "kg m^2", "estimate_I_final"),
        ("final relative error of M_hat", "", "estimate_M_rel_error"),
        ("final relative error of I_hat", "", "estimate_I_rel_error"),
        ("time to stay within 2 % (M)", "s", "estimate_M_converge_time"),
        ("time to stay within 2 % (I)", "s", "estimate_I_converge_time"),
    ):
        s.row(estimates, quantity, unit, name, s.adaptive)
    if "composite" in s.by_controller:
        veh = s.by_controller["composite"].params.vehicle
        truth = f"truth: M = {veh.M + veh.payload_dM:g} kg, I = {veh.I + veh.payload_dI:g} kg m^2"
        if veh.has_payload_step:
            truth += f" (after the payload step at {veh.payload_t:g} s; before it {veh.M:g} kg, {veh.I:g} kg m^2)"
        estimates.notes.append(truth)
        for label in ("M", "I"):
            err = s.m("composite", f"estimate_{label}_rel_error")
            ok = bool(abs(err) <= ESTIMATE_BAND)
            estimates.margins.append(ESTIMATE_BAND - abs(err))
            estimates.checks.append(
                (
                    f"composite |{label}_hat - {label}|/{label} = {_fmt(abs(err))} "
                    f"{'<=' if ok else '>'} {ESTIMATE_BAND}",
                    ok,
                )
            )
    s.decide(estimates, ["composite"])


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
