"""The realtime plant's command: zero-order hold of the newest one, passive while it is too old."""

from __future__ import annotations

import numpy as np

from halfcar_ros.core.command_hold import CommandHold, applied_not_recorded
from halfcar_ros.core.params import defaults

PARAMS = defaults().with_values(runnable=True, **{"sim.mode": "realtime", "sim.duration": 0.1})
H = PARAMS.sim.dt


def test_the_newest_command_is_held_and_a_stale_one_gives_passive_steps_in_one_window() -> None:
    hold = CommandHold(PARAMS)
    timeout = PARAMS.sim.command_timeout
    first = hold.apply(0, 0.0, None)  # before any command: u = 0, not a fallback yet
    assert (first.u_f, first.u_r, first.fallback, first.change) == (0.0, 0.0, False, None)
    command = (0.0, 0.0, 100.0, -50.0)  # computed from the state at t = 0
    applied = hold.apply(1, H, command)
    assert (applied.u_f, applied.u_r, applied.age, applied.fallback) == (100.0, -50.0, H, False)
    late_k = round(timeout / H) + 2  # the same command, now older than the timeout
    stale = hold.apply(late_k, late_k * H, command)
    assert (stale.u_f, stale.u_r, stale.fallback, stale.change) == (0.0, 0.0, True, True)
    again = hold.apply(late_k + 1, (late_k + 1) * H, command)
    assert again.fallback and again.change is None
    fresh = (late_k * H, float(late_k), 10.0, 20.0)
    back = hold.apply(late_k + 2, (late_k + 2) * H, fresh)
    assert (back.u_f, back.fallback, back.change) == (10.0, False, False)
    report = hold.report()
    assert report["fallback_steps"] == 2 and report["fallback_episodes"] == 1
    assert report["fallback_windows"] == [[late_k * H, (late_k + 2) * H]]


def test_the_commands_applied_are_read_back_from_the_states_and_a_recording_lacking_some_is_caught() -> None:
    """Forward: the hold over 100 steps, the controller answering each state a step later, silent
    for steps 40-69 (a kill); the states as the plant publishes them (state k: the age and flag of
    step k - 1).  Backward: the applied commands the recording lacks, and nothing else."""
    params = defaults().with_values(
        runnable=True, **{"sim.mode": "realtime", "sim.duration": 0.1, "sim.command_timeout": 0.01}
    )
    h = params.sim.dt
    hold = CommandHold(params)
    sent = {k: (k * h, float(k), 1.0 + k, -1.0) for k in range(100) if not 40 <= k < 70}
    newest, age, flag, rows = None, 0.0, 0.0, []
    for k in range(101):
        t = k * h
        rows.append((t, age, flag))
        if k - 1 in sent:  # the answer to state k - 1 arrives before step k
            newest = sent[k - 1]
        applied = hold.apply(k, t, newest)
        age, flag = applied.age, 1.0 if applied.fallback else 0.0
    t_s, age_s, flag_s = (np.array(c) for c in zip(*rows, strict=True))
    applied_steps = {k for k in sent if k < 99 and not 40 <= k < 70} - {0}  # step 0's is taken as "none yet"
    assert flag_s.sum() > 0  # the silence outlasted the timeout: passive steps, whose held command is not applied
    everything = np.array([c[0] for c in sent.values()])
    assert applied_not_recorded(t_s, age_s, flag_s, everything, h).size == 0
    lost = [37, 38, 39, 75]  # the killed writer's last three, and one after the restart
    kept = np.array([c[0] for k, c in sent.items() if k not in lost])
    np.testing.assert_allclose(applied_not_recorded(t_s, age_s, flag_s, kept, h), np.array(lost) * h, atol=1e-12)
    never_applied = np.array([c[0] for k, c in sent.items() if k in applied_steps])  # k = 99: after the last step
    assert applied_not_recorded(t_s, age_s, flag_s, never_applied, h).size == 0
