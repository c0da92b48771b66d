"""Grid files: expansion, sampling, scoping, and validation like a params file (one line, exit 2)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from halfcar_ros.core.params import ParamError
from halfcar_ros.sweep.grid import chunk_count, load_grid, make_task
from halfcar_ros.sweep.sampling import Range, sample_points, unit_points

from .conftest import CONFIG, SMALL_GRID


def test_the_grid_expands_to_every_combination_with_scoped_values(small_grid: Path) -> None:
    grid = load_grid(small_grid)
    assert grid.size == 2 * 2 * 2 * 2 and grid.controllers == ("passive", "conventional", "composite")
    assert grid.columns == ("vehicle.M", "controller.gamma_1@conventional", "road", "vehicle.I", "road.iso_seed")
    seen = {tuple(grid.scenario_values(i)[1].values()) for i in range(grid.size)}
    assert len(seen) == grid.size  # every scenario different
    values, labels = grid.scenario_values(3)
    assert labels["road"] in ("iso8608 C", "bump 0.1")
    conv = grid.run_params(values, "conventional")
    comp = grid.run_params(values, "composite")
    assert conv.controller.gamma_1 == labels["controller.gamma_1@conventional"]
    assert comp.controller.gamma_1 == 1.0e-5  # the base's: the scoped axis is the conventional law's only
    assert conv.sim.duration == 0.6 and conv.vehicle.M == labels["vehicle.M"]
    assert isinstance(labels["road.iso_seed"], int) and 1 <= labels["road.iso_seed"] <= 50
    assert 450.0 <= labels["vehicle.I"] <= 750.0
    assert chunk_count(grid) == 8 and [s[0] for s in make_task(grid, 7).scenarios] == [14, 15]


def test_sampling_is_reproducible_and_covers_the_ranges() -> None:
    ranges = (Range("vehicle.M", low=900.0, high=1500.0), Range("road.iso_class", choices=("A", "B", "C")))
    for method in ("montecarlo", "lhs", "sobol"):
        a = sample_points(ranges, method, 64, 7)
        assert a == sample_points(ranges, method, 64, 7)
        assert a != sample_points(ranges, method, 64, 8)
        masses = np.array([p["vehicle.M"] for p in a])
        assert masses.min() >= 900.0 and masses.max() <= 1500.0
        assert {p["road.iso_class"] for p in a} == {"A", "B", "C"}
    # a Latin hypercube puts exactly one point in each of the count strata of every dimension
    u = unit_points("lhs", 2, 16, 1)
    for d in range(2):
        assert sorted(np.floor(u[:, d] * 16).astype(int)) == list(range(16))


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (("vehicle.M: [900.0, 1450.0]", "vehicle.M: [900.0, 1450]"), r"grid.yaml: parameter 'vehicle.M'.*1450\.0"),
        (("vehicle.M: [900.0, 1450.0]", "vehicle.Mass: [900.0]"), r"'vehicle.Mass': unknown parameter; did you mean"),
        (("@conventional", "@fuzzy"), r"unknown controller '@fuzzy'"),
        (("vehicle.I: [450.0, 750.0]", "vehicle.I: [450.0, -1.0]"), r"parameter 'vehicle.I': got -1.0"),
        (("road.iso_class: C", "road.iso_class: Z"), r"parameter 'road.iso_class': got 'Z'"),
        (("method: sobol", "method: halton"), r"method:' must be one of montecarlo, lhs, sobol"),
        (("vehicle.M: [900.0, 1450.0]", "controller.M_hat_0: [1600.0]"), r"'controller.M_hat_0': 1600.0 must lie in"),
        (("chunk: 2", "chunky: 2"), r"unknown key 'chunky'"),
    ],
)
def test_a_bad_grid_value_is_one_line_naming_the_parameter_and_exit_2(
    tmp_path: Path, change: tuple[str, str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    from halfcar_ros.cli.sweep import main

    path = tmp_path / "grid.yaml"
    path.write_text(SMALL_GRID.replace(*change))
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exited:
        main([str(path), "--out", str(out), "--workers", "0"])
    assert exited.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "grid.yaml" in err
    assert re.search(message, err), err
    assert not out.exists()  # nothing ran, nothing was written


def test_a_combination_that_is_invalid_as_a_whole_is_refused_before_anything_runs(tmp_path: Path) -> None:
    path = tmp_path / "grid.yaml"
    path.write_text(
        f"base: {CONFIG}\ncontrollers: [composite]\naxes:\n  controller.M_min: [900.0, 1200.0]\n"
        "  controller.M_hat_0: [1000.0, 1300.0]\n"
    )
    grid = load_grid(path)
    with pytest.raises(ParamError, match=r"parameter 'controller.M_hat_0': 1000.0 must lie in \[M_min, M_max\]"):
        grid.validate()


def test_an_unreachable_scheduler_is_one_line_and_exit_2(
    small_grid: Path, tmp_path: Path, capsys, monkeypatch: pytest.MonkeyPatch
) -> None:
    import socket

    from halfcar_ros.cli.sweep import main
    from halfcar_ros.sweep import execute

    monkeypatch.setattr(execute, "CONNECT_TIMEOUT", "2s")  # the real client, only a shorter wait
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(SystemExit) as exited:
        main([str(small_grid), "--out", str(tmp_path / "out"), "--scheduler", f"tcp://127.0.0.1:{port}", "--quiet"])
    assert exited.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len([line for line in err if "error:" in line]) == 1 and "cannot reach a Dask scheduler" in err[-1]
    assert not (tmp_path / "out").exists()  # nothing half-written
