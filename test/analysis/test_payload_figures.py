"""analyze marks a payload step (MODEL.md section 3a) in every time-series figure and draws the loaded truth."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt

from halfcar_ros.analysis import figures
from halfcar_ros.analysis.runs import run_from_fields
from halfcar_ros.core.params import defaults
from halfcar_ros.core.simulation import simulate


def _run(controller: str, **extra: float):
    p = defaults().with_values(**{"sim.duration": 1.5, "controller.algorithm": controller, **extra})
    return run_from_fields(simulate(p).as_fields(), p, name=controller)


def test_the_step_is_a_labelled_vertical_line_and_the_estimates_show_both_truths(tmp_path: Path) -> None:
    step = {"vehicle.payload_t": 0.8, "vehicle.payload_dM": 250.0, "vehicle.payload_dI": 90.0}
    runs = [_run("composite", **step), _run("passive", **step)]
    assert figures.payload_step_time(runs[0]) == 0.8
    fig, ax = plt.subplots()
    figures._mark_payload_steps(ax, runs, first_panel=True)
    lines = [line for line in ax.lines if line.get_label() == "payload step"]
    assert len(lines) == 1 and list(lines[0].get_xdata()) == [0.8, 0.8]
    plt.close(fig)
    assert figures._truths(1100.0, 250.0, runs[0]) == (1100.0, 1350.0)
    written = figures.write_figures(runs, tmp_path)
    assert {p.name for p in written} >= {"estimates.png", "body.png", "energy_balance.png"}
    assert all(p.stat().st_size > 0 for p in written)


def test_no_line_without_a_step_or_with_a_step_after_the_run() -> None:
    plain = _run("passive")
    late = _run("passive", **{"vehicle.payload_t": 9.0, "vehicle.payload_dM": 100.0})
    assert figures.payload_step_time(plain) is None
    assert figures.payload_step_time(late) is None
    fig, ax = plt.subplots()
    figures._mark_payload_steps(ax, [plain, late], first_panel=True)
    assert len(ax.lines) == 0
    plt.close(fig)
    assert figures._truths(1100.0, 100.0, late) == (1100.0,)
