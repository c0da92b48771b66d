"""Bad input through the real executables: exit code 2, ONE stderr line, no output left behind.

Every case runs an installed executable (``install/halfcar_ros/lib/halfcar_ros/<exe>``, as
``ros2 run`` resolves it) as a subprocess and checks:

* exit code 2;
* exactly one non-empty line on stderr, no traceback, that names the file (or the command-line
  option), the parameter or the line, and what is allowed (each case lists the fragments);
* nothing was created: neither the ``--out`` folder nor anything else (e.g. ``run_graph_*``
  temporary log folders) next to the inputs.

The cases run concurrently (a few at a time) in a module fixture; each case is its own test.
The core loader's messages are tested in test/core/test_params.py; these go through argparse, the
node's pre-validation and the CLIs' error handling.  Domains 111 (nodes) -- no node gets past
validation, so nothing is ever published.
"""

from __future__ import annotations

import os
import subprocess
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from halfcar_ros.graph.processes import package_lib_dir

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config" / "halfcar.yaml"
DOMAIN = "111"


def section(body: str, key: str = "/**") -> str:
    """A params file with ``body`` (YAML lines under ros__parameters, 4-space indented)."""
    return f"{key}:\n  ros__parameters:\n" + "".join(f"    {line}\n" for line in body.strip("\n").splitlines())


def seed_with(old: str, new: str) -> str:
    """The shipped config with one line replaced (the whole seed file stays valid otherwise)."""
    text = CONFIG.read_text()
    assert text.count(old + "\n") == 1, old
    return text.replace(old + "\n", new + "\n")


CSV_ROAD = section("road:\n  type: csv\n  csv_path: road.csv")


@dataclass
class Case:
    """One bad input: which executable, its files, its arguments (``{dir}`` = the case folder)."""

    exe: str
    args: list[str]
    expect: list[str]  # fragments the one stderr line must contain ({dir} is replaced)
    files: dict[str, str] = field(default_factory=dict)
    setup: Callable[[Path], None] | None = None


def _params(name: str = "params.yaml") -> list[str]:
    return ["--params", "{dir}/" + name]


def _corrupt_bag(folder: Path) -> None:
    """A small finished bag in ``folder/bag`` with one byte of a chunk flipped."""
    import numpy as np

    from halfcar_ros.bag.record import write_topic_rows
    from halfcar_ros.topics import STATE

    rows = np.zeros((200, STATE.size))
    rows[:, 0] = np.arange(200) * 1e-3
    rows[:, 1] = np.arange(200)
    write_topic_rows(folder / "bag", {STATE.name: rows})
    mcap = next((folder / "bag").glob("*.mcap"))
    data = bytearray(mcap.read_bytes())
    data[len(data) // 3] ^= 0xFF
    mcap.write_bytes(bytes(data))


def _node(name: str = "params.yaml") -> list[str]:
    return ["--ros-args", "--params-file", "{dir}/" + name]


OUT = ["--out", "{dir}/out", "--quiet"]
RG = ["--no-record", "--domain-id", DOMAIN]

CASES: dict[str, Case] = {
    # --- simulate: params files ------------------------------------------------------------------
    "simulate_missing_params_file": Case(
        "simulate", ["--params", "{dir}/nope.yaml", *OUT], ["{dir}/nope.yaml", "params file not found"]
    ),
    "simulate_malformed_yaml": Case(
        "simulate",
        [*_params(), *OUT],
        ["{dir}/params.yaml", "malformed YAML", "line 4"],
        {"params.yaml": section("sim: {rate_hz: [1.0")},
    ),
    "simulate_empty_params_file": Case(
        "simulate", [*_params(), *OUT], ["{dir}/params.yaml", "empty params file", "expected"], {"params.yaml": ""}
    ),
    "simulate_wrong_type_int_for_double": Case(
        "simulate",
        [*_params(), *OUT],
        ["{dir}/params.yaml", "'vehicle.M'", "write 1100.0", "allowed: a floating-point number > 0 [kg]"],
        {"params.yaml": seed_with("      M: 1100.0", "      M: 1100")},
    ),
    "simulate_diverging_plant": Case(
        "simulate",
        [*_params(), *OUT],
        ["{dir}/params.yaml", "the plant diverged in step 0 -> 1", "z_f_dot", "sim.rate_hz = 1000"],
        {"params.yaml": seed_with("      m_f: 80.0", "      m_f: 0.01")},
    ),
    "simulate_wrong_type_string": Case(
        "simulate",
        [*_params(), *OUT],
        ["{dir}/params.yaml", "'sim.duration'", "got '5'", "allowed: a floating-point number in (0, 1e+06] [s]"],
        {"params.yaml": section('sim:\n  duration: "5"')},
    ),
    "simulate_out_of_range": Case(
        "simulate",
        [*_params(), *OUT],
        ["{dir}/params.yaml", "'sim.rate_hz'", "got -5.0", "allowed: a floating-point number in"],
        {"params.yaml": seed_with("      rate_hz: 1000.0", "      rate_hz: -5.0")},
    ),
    "simulate_inverted_bounds": Case(
        "simulate",
        [*_params(), *OUT],
        ["{dir}/params.yaml", "'controller.M_min'", "1600.0", "must be below controller.M_max = 1500.0"],
        {"params.yaml": section("controller:\n  M_min: 1600.0")},
    ),
    "simulate_estimate_outside_bounds": Case(
        "simulate",
        [*_params(), *OUT],
        ["{dir}/params.yaml", "'controller.I_hat_0'", "900.0", "[I_min, I_max] = [400.0, 800.0]"],
        {"params.yaml": section("controller:\n  I_hat_0: 900.0")},
    ),
    "simulate_nan": Case(
        "simulate",
        [*_params(), *OUT],
        ["{dir}/params.yaml", "'vehicle.M'", "got nan", "allowed: a finite number"],
        {"params.yaml": section("vehicle:\n  M: .nan")},
    ),
    "simulate_inf": Case(
        "simulate",
        [*_params(), *OUT],
        ["{dir}/params.yaml", "'vehicle.k_f'", "got inf", "allowed: a finite number"],
        {"params.yaml": section("vehicle:\n  k_f: .inf")},
    ),
    "simulate_unknown_enum": Case(
        "simulate",
        [*_params(), *OUT],
        ["{dir}/params.yaml", "'road.type'", "'sinus'", "allowed: one of sine, bump"],
        {"params.yaml": seed_with("      type: sine", "      type: sinus")},
    ),
    "simulate_typo_names_closest": Case(
        "simulate",
        [*_params(), *OUT],
        ["{dir}/params.yaml", "'controler.k_1'", "unknown parameter", "did you mean 'controller.k_1'"],
        {"params.yaml": section("controler:\n  k_1: 5.0")},
    ),
    "simulate_bad_duration_option": Case(
        "simulate",
        ["--params", str(CONFIG), "--duration", "-1", *OUT],
        [str(CONFIG), "'sim.duration'", "got -1.0", "allowed: a floating-point number in (0, 1e+06] [s]"],
    ),
    "simulate_out_under_a_file": Case(
        "simulate",
        ["--params", str(CONFIG), "--out", "{dir}/a_file/bag", "--quiet"],
        ["{dir}/a_file/bag", "cannot create the bag directory", "is not a directory"],
        {"a_file": "x"},
    ),
    "simulate_out_under_proc": Case(  # root may write anywhere, but no folder can be made in /proc
        "simulate",
        ["--params", str(CONFIG), "--out", "/proc/halfcar_ros_bad_input", "--quiet"],
        ["/proc/halfcar_ros_bad_input", "cannot create the bag directory in /proc"],
    ),
    # --- simulate: CSV road files ----------------------------------------------------------------
    "simulate_csv_missing": Case(
        "simulate",
        [*_params(), *OUT],
        ["{dir}/params.yaml", "'road.csv_path'", "{dir}/road.csv", "does not exist", "allowed: an existing CSV file"],
        {"params.yaml": CSV_ROAD},
    ),
    "simulate_csv_empty": Case(
        "simulate",
        [*_params(), *OUT],
        ["{dir}/road.csv", "line 1", "no data rows", "expected lines of two numbers 'time,height'"],
        {"params.yaml": CSV_ROAD, "road.csv": ""},
    ),
    "simulate_csv_unsorted": Case(
        "simulate",
        [*_params(), *OUT],
        ["{dir}/road.csv", "line 4", "not greater than 0.2 s", "must increase strictly"],
        {"params.yaml": CSV_ROAD, "road.csv": "time,height\n0.0,0.0\n0.2,0.01\n0.1,0.0\n"},
    ),
    "simulate_csv_non_numeric": Case(
        "simulate",
        [*_params(), *OUT],
        ["{dir}/road.csv", "line 3", "'abc' is not a number", "expected two numeric columns"],
        {"params.yaml": CSV_ROAD, "road.csv": "time,height\n0.0,0.0\n0.1,abc\n"},
    ),
    # --- run_graph: validated before any process starts -------------------------------------------
    "run_graph_wrong_type": Case(
        "run_graph",
        [*_params(), *RG, *OUT],
        ["{dir}/params.yaml", "'sim.duration'", "write 3.0"],
        {"params.yaml": section("sim:\n  duration: 3")},
    ),
    "run_graph_unknown_enum_in_file": Case(
        "run_graph",
        [*_params(), *RG, *OUT],
        ["{dir}/params.yaml", "'sim.mode'", "'fast'", "allowed: one of lockstep, realtime"],
        {"params.yaml": section("sim:\n  mode: fast")},
    ),
    "run_graph_typo_names_closest": Case(
        "run_graph",
        [*_params(), *RG, *OUT],
        ["{dir}/params.yaml", "'sim.rate_hx'", "did you mean 'sim.rate_hz'"],
        {"params.yaml": section("sim:\n  rate_hx: 500.0")},
    ),
    "run_graph_unknown_node_section": Case(
        "run_graph",
        [*_params(), *RG, *OUT],
        ["{dir}/params.yaml", "'plant_simulatr'", "allowed: /**, road_profile", "did you mean 'plant_simulator'"],
        {"params.yaml": section("sim: {rate_hz: 500.0}", key="plant_simulatr")},
    ),
    "run_graph_inverted_bounds": Case(
        "run_graph",
        [*_params(), *RG, *OUT],
        ["{dir}/params.yaml", "'controller.I_min'", "must be below controller.I_max"],
        {"params.yaml": section("controller:\n  I_min: 900.0")},
    ),
    "run_graph_override_wrong_type": Case(
        "run_graph",
        ["--params", str(CONFIG), "-p", "sim.substeps:=1.5", *RG, *OUT],
        ["'sim.substeps'", "got 1.5", "allowed: an integer in [1, 1000]"],
    ),
    "run_graph_missing_params_file": Case(
        "run_graph", ["--params", "{dir}/nope.yaml", *RG, *OUT], ["{dir}/nope.yaml", "params file not found"]
    ),
    "run_graph_csv_unsorted": Case(
        "run_graph",
        [*_params(), *RG, *OUT],
        ["{dir}/road.csv", "line 3", "must increase strictly"],
        {"params.yaml": CSV_ROAD, "road.csv": "time,height\n0.5,0.0\n0.1,0.0\n"},
    ),
    "run_graph_csv_empty_recording": Case(  # with the recorder: no bag folder either
        "run_graph",
        [*_params(), "--record", "--domain-id", DOMAIN, *OUT],
        ["{dir}/road.csv", "line 1", "no data rows"],
        {"params.yaml": CSV_ROAD, "road.csv": ""},
    ),
    # --- run_graph's link options (values checked before namespaces are looked for) -----------------
    "run_graph_link_loss_without_two_hosts": Case(
        "run_graph",
        ["--params", str(CONFIG), "--link-loss", "5", *RG, *OUT],
        ["--link-loss", "allowed with --two-hosts only"],
    ),
    "run_graph_discovery_without_two_hosts": Case(
        "run_graph",
        ["--params", str(CONFIG), "--discovery", "static", *RG, *OUT],
        ["--discovery", "allowed with --two-hosts only"],
    ),
    "run_graph_link_loss_out_of_range": Case(
        "run_graph",
        ["--params", str(CONFIG), "--two-hosts", "--link-loss", "150", *RG, *OUT],
        ["--link-loss 150", "allowed: a percentage 0..100"],
    ),
    "run_graph_link_partition_inverted": Case(
        "run_graph",
        ["--params", str(CONFIG), "--two-hosts", "--link-partition", "5:3", *RG, *OUT],
        ["--link-partition 5:3", "allowed: T0:T1", "0 <= T0 < T1"],
    ),
    "run_graph_link_rate_without_unit": Case(
        "run_graph",
        ["--params", str(CONFIG), "--two-hosts", "--link-rate", "2", *RG, *OUT],
        ["--link-rate 2", "allowed: a number and a tc unit", "e.g. 2mbit"],
    ),
    "run_graph_composed_kill_of_a_contained_node": Case(
        "run_graph",
        ["--params", str(CONFIG), "--composed", "--kill", "plant_simulator@1", *RG, *OUT],
        ["--kill plant_simulator@1", "allowed: NODE@SECONDS with NODE one of recorder"],
    ),
    # --- each node as its installed executable ---------------------------------------------------
    "plant_simulator_nan": Case(
        "plant_simulator",
        _node(),
        ["{dir}/params.yaml", "'sim.command_timeout'", "got nan", "allowed: a finite number"],
        {"params.yaml": section("sim:\n  command_timeout: .nan")},
    ),
    "plant_simulator_malformed_yaml": Case(
        "plant_simulator",
        _node(),
        ["{dir}/params.yaml", "malformed YAML"],
        {"params.yaml": "/**:\n  ros__parameters:\n    sim:\n      rate_hz: 1.0\n     mode: x\n"},
    ),
    "controller_estimate_outside_bounds": Case(
        "controller",
        _node(),
        ["{dir}/params.yaml", "'controller.M_hat_0'", "[M_min, M_max] = [900.0, 1500.0]"],
        {"params.yaml": section("controller:\n  M_hat_0: 2000.0")},
    ),
    "controller_unknown_algorithm": Case(
        "controller",
        [*_node(), "-p", "controller.algorithm:=adaptive"],
        ["'controller.algorithm'", "'adaptive'", "allowed: one of passive, conventional, composite, skyhook"],
        {"params.yaml": section("sim:\n  rate_hz: 1000.0")},
    ),
    "controller_empty_value": Case(
        "controller",
        [*_node(), "-p", "controller.algorithm:="],
        ["<command line>", "'controller.algorithm:='", "a value after :="],
        {"params.yaml": section("sim:\n  rate_hz: 1000.0")},
    ),
    "plant_simulator_argument_of_its_own": Case(
        "plant_simulator",
        ["--rate", "500", *_node()],
        ["<command line>", "unknown argument '--rate'", "allowed: -h/--help, and after --ros-args"],
        {"params.yaml": section("sim:\n  rate_hz: 1000.0")},
    ),
    "bag_player_argument_after_the_ros_args": Case(
        "bag_player",
        [*_node(), "--", "run.mcap"],
        ["<command line>", "unknown argument 'run.mcap'"],
        {"params.yaml": "bag_player:\n  ros__parameters:\n    rate: 1.0\n"},
    ),
    "power_monitor_params_file_without_a_path": Case(
        "power_monitor",
        ["--ros-args", "--params-file"],
        ["<command line>", "'--params-file'", "nothing after it"],
    ),
    "road_profile_csv_non_numeric": Case(
        "road_profile",
        _node(),
        ["{dir}/road.csv", "line 3", "'zero' is not a number", "(the road.csv_path of {dir}/params.yaml)"],
        {"params.yaml": CSV_ROAD, "road.csv": "time,height\n0.0,0.0\n0.1,zero\n"},
    ),
    "road_profile_csv_missing": Case(
        "road_profile",
        _node(),
        ["{dir}/params.yaml", "'road.csv_path'", "does not exist"],
        {"params.yaml": CSV_ROAD},
    ),
    "power_monitor_out_of_range": Case(
        "power_monitor",
        _node(),
        ["{dir}/params.yaml", "'vehicle.g'", "got -9.81", "allowed"],
        {"params.yaml": section("vehicle:\n  g: -9.81")},
    ),
    "power_monitor_typo": Case(
        "power_monitor",
        _node(),
        ["{dir}/params.yaml", "'vehicle.u_mx'", "did you mean 'vehicle.u_max'"],
        {"params.yaml": section("vehicle:\n  u_mx: 100.0")},
    ),
    "recorder_output_under_a_file": Case(
        "recorder",
        [*_node(), "-p", "output:={dir}/a_file/bag"],
        ["{dir}/a_file/bag", "'output'", "is not a directory"],
        {"params.yaml": section("sim:\n  rate_hz: 1000.0"), "a_file": "x"},
    ),
    "recorder_bad_flush_interval": Case(
        "recorder",
        [*_node(), "-p", "output:={dir}/out", "-p", "flush_interval:=0.0"],
        ["'flush_interval'", "got 0.0", "allowed: a floating-point number in (0, 60] [s]"],
        {"params.yaml": section("sim:\n  rate_hz: 1000.0")},
    ),
    "bag_player_missing_bag": Case(
        "bag_player",
        ["--ros-args", "-p", "bag:={dir}/nobag"],
        ["{dir}/nobag", "'bag'", "no such bag", "neither a bag directory nor an .mcap file"],
    ),
    "bag_player_corrupt_bag": Case(
        "bag_player",
        ["--ros-args", "-p", "bag:={dir}/bag"],
        ["{dir}/bag", "'bag'", "CRC mismatch (corrupt file)"],
        setup=_corrupt_bag,
    ),
    "analyze_corrupt_bag": Case(
        "analyze", ["{dir}/bag", *OUT], ["{dir}/bag", "CRC mismatch (corrupt file)"], setup=_corrupt_bag
    ),
    "bag_player_negative_rate": Case(
        "bag_player",
        ["--ros-args", "-p", "bag:={dir}/nobag", "-p", "rate:=-1.0"],
        ["'rate'", "got -1.0", "allowed: a floating-point number in [0, 1e+06]"],
    ),
    # --- analyze and bag_repair ------------------------------------------------------------------
    "analyze_missing_bag": Case("analyze", ["{dir}/nobag", *OUT], ["{dir}/nobag", "no such file or folder"]),
    "analyze_not_a_bag": Case(
        "analyze", ["{dir}/notes.txt", *OUT], ["{dir}/notes.txt", "not an MCAP file"], {"notes.txt": "hello\n"}
    ),
    "analyze_crashed_recording": Case(
        "analyze",
        ["{dir}/bag", *OUT],
        ["{dir}/bag", "no metadata.yaml", "run bag_repair"],
        setup=lambda d: ((d / "bag").mkdir(), (d / "bag" / "bag_0.mcap").write_bytes(b"\x89MCAP0\r\n" + bytes(64))),
    ),
    "analyze_out_under_a_file": Case(
        "analyze",
        ["{dir}/bag", "--out", "{dir}/afile/sub", "--quiet"],
        ["--out {dir}/afile/sub", "{dir}/afile is not a folder"],
        {"afile": "x"},
        setup=_corrupt_bag,
    ),
    "analyze_out_under_proc": Case(
        "analyze", ["{dir}/bag", "--out", "/proc/halfcar_out", "--quiet"], ["/proc"], setup=_corrupt_bag
    ),
    "analyze_a_run_without_a_bag": Case(
        "analyze",
        ["{dir}/run", *OUT],
        ["{dir}/run", "no bag (run with --no-record?)", "nothing to analyse"],
        setup=lambda d: ((d / "run").mkdir(), (d / "run" / "summary.json").write_text("{}")),
    ),
    "bag_repair_not_a_bag": Case("bag_repair", ["{dir}/nobag"], ["{dir}/nobag", "not a bag directory"]),
    "bag_repair_garbage_mcap": Case(
        "bag_repair",
        ["{dir}/bag"],
        ["{dir}/bag/bag_0.mcap", "not an MCAP file"],
        setup=lambda d: ((d / "bag").mkdir(), (d / "bag" / "bag_0.mcap").write_bytes(bytes(range(256)) * 8)),
    ),
}


@dataclass
class Outcome:
    folder: Path
    before: set[str]
    after: set[str]
    code: int
    stdout: str
    stderr: str
    seconds: float


def _env() -> dict[str, str]:
    return {
        **os.environ,
        "ROS_DOMAIN_ID": DOMAIN,
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "PYTHONDONTWRITEBYTECODE": "1",
    }


def _listing(folder: Path) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.rglob("*")}


def _run_case(name: str, case: Case, root: Path) -> Outcome:
    folder = root / name
    folder.mkdir()
    for fname, text in case.files.items():
        (folder / fname).write_text(text)
    if case.setup is not None:
        case.setup(folder)
    before = _listing(folder)
    args = [a.replace("{dir}", str(folder)) for a in case.args]
    started = time.monotonic()
    result = subprocess.run(
        [str(package_lib_dir() / case.exe), *args],
        capture_output=True,
        text=True,
        env=_env(),
        cwd=folder,
        timeout=120,
    )
    return Outcome(
        folder, before, _listing(folder), result.returncode, result.stdout, result.stderr, time.monotonic() - started
    )


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Outcome]:
    root = tmp_path_factory.mktemp("bad_input")
    with ThreadPoolExecutor(max_workers=4) as pool:
        futures = {name: pool.submit(_run_case, name, case, root) for name, case in CASES.items()}
        return {name: future.result() for name, future in futures.items()}


def test_there_are_at_least_20_cases_over_every_executable() -> None:
    assert len(CASES) >= 20
    exes = {case.exe for case in CASES.values()}
    assert {"simulate", "run_graph", "analyze", "bag_repair"} <= exes
    assert {"road_profile", "plant_simulator", "controller", "power_monitor", "recorder", "bag_player"} <= exes


@pytest.mark.parametrize("name", sorted(CASES))
def test_bad_input_exits_2_with_one_line_and_leaves_nothing(name: str, outcomes: dict[str, Outcome]) -> None:
    case, got = CASES[name], outcomes[name]
    lines = [line for line in got.stderr.splitlines() if line.strip()]
    context = f"{name}: exit {got.code}\nstderr:\n{got.stderr}\nstdout:\n{got.stdout}"
    assert got.code == 2, context
    assert len(lines) == 1, context
    line = lines[0]
    assert line.startswith(f"{case.exe}: error: "), context
    assert "Traceback" not in got.stderr
    for fragment in case.expect:
        assert fragment.replace("{dir}", str(got.folder)) in line, f"{fragment!r} not in {line!r}"
    assert got.after == got.before, f"{name}: left behind {sorted(got.after - got.before)}"
