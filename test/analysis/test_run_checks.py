"""When a recorded run is complete, and when a realtime run is degraded (no claim decided on it)."""

from __future__ import annotations

from typing import Any

import numpy as np

from halfcar_ros.analysis.claims import UNDECIDED, evaluate
from halfcar_ros.analysis.run_checks import MAX_LATE_COMMAND_SHARE, degradation, incomplete_reason
from halfcar_ros.analysis.runs import Run, run_from_fields
from halfcar_ros.analysis.synthetic import synthetic_rows
from halfcar_ros.core.metrics import run_metrics
from halfcar_ros.core.params import defaults
from halfcar_ros.topics import LAYOUTS, STATE

PARAMS = defaults().with_values(runnable=True, **{"sim.duration": 1.0})
REALTIME = PARAMS.with_values(runnable=True, **{"sim.mode": "realtime"})


def _run(controller: str, params: Any = PARAMS, **edits: Any) -> Run:
    rows = synthetic_rows(params, controller)
    state = rows[STATE.name]
    state[:, STATE.index("command_age")] = params.sim.dt  # a command one period old, as in realtime
    for field, (first, last, value) in edits.items():
        state[first:last, STATE.index(field)] = value
    topics = {topic: dict(zip(LAYOUTS[topic].fields, rows[topic].T, strict=True)) for topic in rows}
    return run_from_fields(topics, params, controller=controller, mode=params.sim.mode)


def test_a_clean_realtime_run_is_not_degraded_and_a_lockstep_run_never_is() -> None:
    assert degradation(_run("composite", REALTIME), {}) == []
    assert degradation(_run("composite", PARAMS, passive_fallback=(10, 20, 1.0)), {}) == []  # lockstep


def test_one_passive_fallback_step_degrades_a_realtime_run() -> None:
    reasons = degradation(_run("composite", REALTIME, passive_fallback=(500, 501, 1.0)), {})
    assert reasons == ["passive fallback on 1 steps (the controller was not in the loop)"]


def test_a_held_road_degrades_a_realtime_run() -> None:
    summary = {"nodes": {"plant_simulator": {"road_holds": 3}}}
    reasons = degradation(_run("composite", REALTIME), summary)
    assert len(reasons) == 1 and reasons[0].startswith("the road was held on 3 steps")


def test_late_commands_degrade_a_realtime_run_beyond_the_bound_only() -> None:
    steps = REALTIME.sim.steps + 1
    allowed = int(MAX_LATE_COMMAND_SHARE * steps)
    late_age = 2 * REALTIME.sim.dt
    other = (100, 100 + allowed + 2, 2999.0)  # a force other than the on-time command's (3000 N)
    assert degradation(_run("composite", REALTIME, command_age=(100, 100 + allowed, late_age), u_f=other), {}) == []
    reasons = degradation(_run("composite", REALTIME, command_age=(100, 100 + allowed + 2, late_age), u_f=other), {})
    assert len(reasons) == 1 and "older than one period" in reasons[0]


def test_a_late_command_that_applied_the_on_time_force_does_not_degrade_a_run() -> None:
    """The passive law's commands are all 0: a late one applies what the on-time one would have."""
    steps = REALTIME.sim.steps + 1
    late = (100, 100 + int(MAX_LATE_COMMAND_SHARE * steps) + 5, 2 * REALTIME.sim.dt)
    assert degradation(_run("passive", REALTIME, command_age=late), {}) == []
    composite = _run("composite", REALTIME, command_age=late, u_f=(late[0], late[1], 2999.0))
    assert len(degradation(composite, {})) == 1
    # the same late steps, their forces now the on-time commands' (state k applies the command of t_(k-2))
    state, command = composite.topics["/halfcar/state"], composite.topics["/halfcar/command"]
    for k in range(late[0], late[1]):
        state["u_f"][k], state["u_r"][k] = command["u_f"][k - 2], command["u_r"][k - 2]
    assert degradation(composite, {}) == []
    del composite.topics["/halfcar/command"]  # no record of the on-time commands: late is late
    assert len(degradation(composite, {})) == 1


def test_every_claim_on_a_degraded_run_is_not_decided_with_the_reason() -> None:
    runs = [_run(c, REALTIME) for c in ("passive", "conventional", "composite")]
    metrics = {r.name: run_metrics(r.topics, r.params) for r in runs}
    decided = [c.verdict for c in evaluate(runs, metrics)]
    assert UNDECIDED not in decided
    runs[2].degraded = ["passive fallback on 1 steps (the controller was not in the loop)"]
    claims = evaluate(runs, metrics)
    involving_composite = [c for c in claims if c.key != "road_holding" or True]
    for claim in involving_composite:
        assert claim.verdict == UNDECIDED, claim.key
        assert any("composite is a degraded realtime run: passive fallback" in n for n in claim.notes), claim.notes


def test_missing_road_rows_and_a_bag_that_lost_messages_are_incomplete() -> None:
    run = _run("composite")
    assert incomplete_reason(run, {}) is None
    road = run.topics["/halfcar/road"]
    keep = np.arange(road["k"].size) != 7
    run.topics["/halfcar/road"] = {k: v[keep] for k, v in road.items()}
    assert "1000 road rows for 1001 states" in (incomplete_reason(run, {}) or "")
    verdict = {"recording": {"missing": 2, "topics": {"/halfcar/command": {"missing": 2}}}}
    reason = incomplete_reason(_run("composite"), verdict) or ""
    assert "the bag lacks messages its nodes published: /halfcar/command 2" in reason


def test_a_bag_lacking_commands_the_plant_applied_is_incomplete() -> None:
    """The states say which command each step applied (t - h - command_age); the bag must hold it."""
    run = _run("composite", REALTIME)
    assert incomplete_reason(run, {}) is None
    command = run.topics["/halfcar/command"]
    h = REALTIME.sim.dt
    keep = (command["t"] < 0.5 - h / 2) | (command["t"] > 0.52 + h / 2)  # 21 commands of t = 0.50-0.52 s
    run.topics["/halfcar/command"] = {k: v[keep] for k, v in command.items()}
    reason = incomplete_reason(run, {}) or ""
    assert "the bag lacks 21 commands the plant applied (t = 0.500 to 0.520 s" in reason, reason
    passive = _run("composite", REALTIME, passive_fallback=(200, 1001, 1.0))  # from step 199 on, none applied
    passive.topics["/halfcar/command"] = {k: v[keep] for k, v in passive.topics["/halfcar/command"].items()}
    assert incomplete_reason(passive, {}) is None
