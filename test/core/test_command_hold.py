"""The realtime plant's command: zero-order hold of the newest one, passive while it is too old."""

from __future__ import annotations

from halfcar_ros.core.command_hold import CommandHold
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
