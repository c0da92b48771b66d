"""A realtime run's passive-fallback windows from its states: the note and the figure of ``analyze``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from halfcar_ros.analysis.fallback import fallback_note, fallback_windows, write_fallback_figures
from halfcar_ros.analysis.runs import Run
from halfcar_ros.core.params import defaults

H = 1e-3


def _run(flags: np.ndarray, mode: str = "realtime") -> Run:
    t = np.arange(flags.size) * H
    params = defaults().with_values(runnable=True, **{"sim.mode": mode})
    state = {"t": t, "k": np.arange(flags.size, dtype=float), "passive_fallback": flags,
             "command_age": np.where(flags != 0, 0.1, H)}  # fmt: skip
    return Run("rt", "here", params, {"/halfcar/state": state}, "composite", mode)


def test_windows_are_the_runs_of_flagged_states_from_the_step_before() -> None:
    flags = np.zeros(100)
    flags[10:20] = 1  # states 10..19: steps from t_9 to t_19
    flags[50] = 1
    flags[99] = 1
    windows = fallback_windows(np.arange(100) * H, flags, H)
    assert [(round(a, 6), round(b, 6), n) for a, b, n in windows] == [(0.009, 0.019, 10), (0.049, 0.05, 1),
                                                                       (0.098, 0.099, 1)]  # fmt: skip
    assert fallback_windows(np.arange(5) * H, np.zeros(5), H) == []


def test_the_note_lists_the_longest_windows_and_the_figure_is_written(tmp_path: Path) -> None:
    flags = np.zeros(3000)
    flags[1000:2000] = 1
    for i in range(6):
        flags[2100 + 100 * i] = 1
    run = _run(flags)
    note = fallback_note(run)
    assert note is not None
    assert note.startswith("passive fallback windows in the bag (command older than sim.command_timeout = 5 ms): ")
    assert "0.999-1.999 s (1000 steps)" in note and "and 2 shorter" in note
    assert note.endswith("1006 steps in 7 windows")
    [path] = write_fallback_figures([run], tmp_path)
    assert path.name == "fallback_rt.png" and path.stat().st_size > 1000


def test_nothing_for_lockstep_runs_or_runs_without_fallback(tmp_path: Path) -> None:
    flags = np.zeros(100)
    flags[5] = 1
    assert fallback_note(_run(flags, "lockstep")) is None
    assert fallback_note(_run(np.zeros(100))) is None
    assert write_fallback_figures([_run(np.zeros(100))], tmp_path) == []
