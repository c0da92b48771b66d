"""simulate (the offline closed loop as a command): warnings on stderr, and what analysis makes of them."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from halfcar_ros.core.params import defaults, dump_params_yaml


def test_a_csv_road_shorter_than_the_run_is_warned_about_and_noted_by_analyze(tmp_path: Path, capsys) -> None:
    from halfcar_ros.cli.analyze import main as analyze
    from halfcar_ros.cli.simulate import main as simulate

    road = tmp_path / "road.csv"
    road.write_text("time,height\n0.0,0.0\n0.3,0.01\n0.5,0.0\n")
    params = tmp_path / "params.yaml"
    p = defaults().with_values(**{"road.type": "csv", "road.csv_path": str(road), "sim.duration": 1.0})
    params.write_text(dump_params_yaml(p))
    with pytest.raises(SystemExit) as exit_info:
        simulate(["--params", str(params), "--out", str(tmp_path / "run"), "--quiet"])
    assert exit_info.value.code in (0, None)
    expected = (
        f"road.csv_path {road}: the profile ends at t = 0.5 s (front wheel) and the run lasts 1 s: the height is "
        "held at 0 m over the last 0.5 s"
    )
    assert f"simulate: warning: {expected}" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:
        analyze([str(tmp_path / "run"), "--out", str(tmp_path / "report"), "--no-figures", "--quiet"])
    assert exit_info.value.code in (0, None)
    (run,) = json.loads((tmp_path / "report" / "metrics.json").read_text())["runs"].values()
    assert expected in run["notes"]
