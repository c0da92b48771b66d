"""Parameter schema, params-file loading and validation (bad input -> one line, exit code 2)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from halfcar_ros.core.params import (
    SCHEMA,
    SPECS,
    ParamError,
    defaults,
    dump_params_yaml,
    load_params,
    markdown_table,
)

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config" / "halfcar.yaml"


def write(tmp_path: Path, text: str, name: str = "params.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def section(body: str, key: str = "/**") -> str:
    indented = "\n".join("    " + line for line in body.strip().splitlines())
    return f"{key}:\n  ros__parameters:\n{indented}\n"


def test_defaults_are_the_seed_values() -> None:
    p = defaults()
    v = p.vehicle
    assert (v.M, v.I, v.m_f, v.m_r) == (1100.0, 580.0, 80.0, 80.0)
    assert (v.k_f, v.k_r, v.c_f, v.c_r) == (16000.0, 16000.0, 1400.0, 1600.0)
    assert (v.k_tf, v.k_tr, v.c_tf, v.c_tr) == (190000.0, 190000.0, 1550.0, 1650.0)
    assert (v.a, v.b, v.travel_limit, v.u_max) == (1.6, 1.7, 0.10, 3000.0)
    assert p.initial.as_tuple() == (0.02, 0.0, 0.01, 0.0, 0.0, 0.0, 0.0, 0.0)
    c = p.controller
    assert (c.M_min, c.M_max, c.I_min, c.I_max, c.M_hat_0, c.I_hat_0, c.T_r) == (900, 1500, 400, 800, 1000, 500, 1.5)
    assert p.road.type == "sine" and p.road.speed == 20.0 and p.road.rear_delay
    assert p.sim.rate_hz == 1000.0 and p.sim.duration == 5.0 and p.sim.steps == 5000
    # static tyre loads, MODEL section 2
    assert v.static_tyre_load_front == pytest.approx((1100 * 1.7 / 3.3 + 80) * 9.81)
    assert v.static_tyre_load_rear == pytest.approx((1100 * 1.6 / 3.3 + 80) * 9.81)


def test_shipped_config_is_the_defaults() -> None:
    loaded = load_params(CONFIG)
    assert loaded.flat() == defaults().flat()


def test_dump_and_reload_round_trip(tmp_path: Path) -> None:
    p = defaults().with_values(**{"vehicle.M": 1234.5, "road.type": "bump", "sim.substeps": 4})
    again = load_params(write(tmp_path, dump_params_yaml(p)))
    assert again.flat() == p.flat()


def test_node_section_overrides_all_nodes_section(tmp_path: Path) -> None:
    text = section("vehicle:\n  M: 1200.0") + section("vehicle:\n  M: 1300.0", key="plant_simulator")
    path = write(tmp_path, text)
    assert load_params(path, node="plant_simulator").vehicle.M == 1300.0
    assert load_params(path, node="controller").vehicle.M == 1200.0


def test_relative_csv_path_resolves_against_the_params_file(tmp_path: Path) -> None:
    (tmp_path / "road.csv").write_text("0.0,0.0\n1.0,0.01\n", encoding="utf-8")
    path = write(tmp_path, section("road:\n  type: csv\n  csv_path: road.csv"))
    assert load_params(path).road.csv_path == str((tmp_path / "road.csv").resolve())


BAD_VALUES = [
    # (YAML body, parameter named in the message, fragment of what is allowed)
    ("vehicle:\n  M: -1100.0", "vehicle.M", "> 0"),
    ("vehicle:\n  M: 1100", "vehicle.M", "1100.0"),
    ("vehicle:\n  M: heavy", "vehicle.M", "floating-point"),
    ("vehicle:\n  k_tf: .nan", "vehicle.k_tf", "finite"),
    ("vehicle:\n  c_f: .inf", "vehicle.c_f", "finite"),
    ("vehicle:\n  damper_asymmetric: 1", "vehicle.damper_asymmetric", "true or false"),
    ("road:\n  type: cobblestone", "road.type", "sine, bump, iso8608, csv, flat"),
    ("road:\n  iso_class: Z", "road.iso_class", "A, B, C, D, E, F, G, H"),
    ("controller:\n  algorithm: compsite", "controller.algorithm", "composite"),
    ("controller:\n  M_min: 1600.0", "controller.M_min", "below controller.M_max"),
    ("controller:\n  I_min: 900.0", "controller.I_min", "below controller.I_max"),
    ("controller:\n  M_hat_0: 1600.0", "controller.M_hat_0", "[M_min, M_max]"),
    ("controller:\n  I_hat_0: 300.0", "controller.I_hat_0", "[I_min, I_max]"),
    ("sim:\n  substeps: 0", "sim.substeps", "in [1, 1000]"),
    ("sim:\n  substeps: 2.0", "sim.substeps", "integer"),
    ("sim:\n  mode: turbo", "sim.mode", "lockstep, realtime"),
    ("vehicle:\n  mass: 1100.0", "vehicle.mass", "did you mean"),
    ("vehicle:\n  mf: 80.0", "vehicle.mf", "did you mean 'vehicle.m_f'"),
    ("vehicle:\n  Mass: 1100.0", "vehicle.Mass", "did you mean 'vehicle.M'"),
    ("vehicle:\n  kf: 1.0", "vehicle.kf", "did you mean 'vehicle.k_f'"),
    ("vehicel:\n  M: 1100.0", "vehicel.M", "did you mean 'vehicle.M'"),
    ("sim:\n  duration: 1.0005", "sim.duration", "not a whole number of steps at 1000 Hz (1000.5)"),
    ("sim:\n  mode: realtime\n  command_timeout: 0.002", "sim.command_timeout", "shorter than 3 steps (0.003 s)"),
    ("sim:\n  duration: 1000.0005", "sim.duration", "not a whole number of steps at 1000 Hz (1000000.5)"),
    ("road:\n  type: csv", "road.csv_path", "CSV file"),
    ("road:\n  type: csv\n  csv_path: nowhere.csv", "road.csv_path", "does not exist"),
    ("vehicle:\n  M: [1100.0]", "vehicle.M", "single value"),
    ("road:\n  iso_seed: -3", "road.iso_seed", "in [0,"),
]


@pytest.mark.parametrize(("body", "param", "allowed"), BAD_VALUES, ids=[b[1] + ":" + b[0][-12:] for b in BAD_VALUES])
def test_bad_value_names_file_parameter_and_what_is_allowed(
    tmp_path: Path, body: str, param: str, allowed: str
) -> None:
    path = write(tmp_path, section(body))
    with pytest.raises(ParamError) as info:
        load_params(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(str(path))
    assert f"'{param}'" in message
    assert allowed in message


BAD_FILES = [
    ("", "empty params file"),
    ("/**:\n  ros__parameters:\n    vehicle: {M: 1100.0\n", "malformed YAML at line"),
    ("- just\n- a list\n", "top level must be a mapping"),
    ("/**:\n  vehicle:\n    M: 1100.0\n", "must contain 'ros__parameters:'"),
    ("plant_simulatr:\n  ros__parameters:\n    vehicle: {M: 1.0}\n", "did you mean 'plant_simulator'"),
]


@pytest.mark.parametrize(("text", "fragment"), BAD_FILES)
def test_bad_file_gives_one_line(tmp_path: Path, text: str, fragment: str) -> None:
    path = write(tmp_path, text)
    with pytest.raises(ParamError) as info:
        load_params(path)
    assert "\n" not in str(info.value) and fragment in str(info.value) and str(path) in str(info.value)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ParamError, match="params file not found"):
        load_params(tmp_path / "absent.yaml")


def test_every_spec_default_passes_its_own_check() -> None:
    for spec in SCHEMA:
        assert spec.check(spec.default, "<schema>") == spec.default
        assert spec.description and (spec.unit is not None)


def test_markdown_table_lists_every_parameter() -> None:
    table = markdown_table()
    for name in SPECS:
        assert f"`{name}`" in table


@pytest.mark.parametrize(
    ("body", "param"),
    [
        ("vehicle:\n  M: 0.0", "vehicle.M"),
        ("road:\n  type: gravel", "road.type"),
        ("sim:\n  rate_hz: 1000", "sim.rate_hz"),
    ],
)
def test_simulate_executable_exits_2_with_one_line(tmp_path: Path, body: str, param: str) -> None:
    """The real ``simulate`` entry point (a separate interpreter): exit code 2 and a single stderr line."""
    path = write(tmp_path, section(body))
    out = tmp_path / "bag"
    result = subprocess.run(
        [
            sys.executable,
            "-c",
            "from halfcar_ros.cli.simulate import main; main()",
            "--params",
            str(path),
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=60,
    )
    assert result.returncode == 2, result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    assert f"'{param}'" in lines[0] and str(path) in lines[0]
    assert not out.exists(), "nothing may be left behind on bad input"


def test_checks_for_a_run_to_come_are_not_applied_to_a_recorded_run(tmp_path: Path) -> None:
    """A lockstep run at 100 Hz keeps the default command_timeout (realtime only); the parameters of
    a recorded run (analysis) are read without the run-time checks, so an older bag stays readable."""
    load_params(write(tmp_path, section("sim:\n  rate_hz: 100.0")))
    odd = write(tmp_path, section("sim:\n  duration: 1.0005"))
    with pytest.raises(ParamError):
        load_params(odd)
    assert load_params(odd, runnable=False).sim.duration == 1.0005
