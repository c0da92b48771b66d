"""A node's command line: --ros-args parsing, rcl's typing and precedence, validation before rclpy.init."""

from __future__ import annotations

from pathlib import Path

import pytest

from halfcar_ros.core.params import ParamError
from halfcar_ros.nodes.ros_args import RosArgs, format_override, parse_ros_args, parse_value, prevalidate

CONFIG = str(Path(__file__).resolve().parents[2] / "config" / "halfcar.yaml")


def test_parse_ros_args_finds_files_and_overrides() -> None:
    args = parse_ros_args(
        [
            "exe",
            "--ros-args",
            "--params-file",
            "a.yaml",
            "-p",
            "sim.duration:=2.0",
            "-p",
            "controller:controller.algorithm:=passive",
        ]
    )
    assert args.params_files == ["a.yaml"]
    assert args.overrides == {"sim.duration": 2.0}
    assert args.node_overrides == {"controller": {"controller.algorithm": "passive"}}


@pytest.mark.parametrize(
    ("text", "value"), [("3", 3), ("3.0", 3.0), ("1e-07", 1e-07), ("true", True), ("sine", "sine"), ("", "")]
)
def test_values_are_typed_as_rcl_types_them(text: str, value: object) -> None:
    parsed = parse_value(text)
    assert parsed == value and type(parsed) is type(value)


@pytest.mark.parametrize("value", [2.0, 1e-07, 3, True, "composite", 1e6])
def test_format_override_round_trips(value: object) -> None:
    parsed = parse_value(format_override(value))
    assert parsed == value and type(parsed) is type(value)


def test_node_section_wins_over_plain_p_and_node_p_wins_over_the_file(tmp_path: Path) -> None:
    path = tmp_path / "p.yaml"
    path.write_text(
        Path(CONFIG).read_text() + "controller:\n  ros__parameters:\n    controller:\n      algorithm: passive\n"
    )
    plain = RosArgs([str(path)], {"controller.algorithm": "conventional"})
    assert prevalidate("controller", plain)[0].controller.algorithm == "passive"  # as rclpy does
    assert prevalidate("plant_simulator", plain)[0].controller.algorithm == "conventional"
    own = RosArgs([str(path)], {}, {"controller": {"controller.algorithm": "conventional"}})
    assert prevalidate("controller", own)[0].controller.algorithm == "conventional"


def test_one_name_per_setting_and_node_local_parameters() -> None:
    """The law is controller.algorithm only (no alias); node-local names belong to their node."""
    own = RosArgs([CONFIG], {}, {"controller": {"controller.algorithm": "passive"}})
    params, local = prevalidate("controller", own)
    assert params.controller.algorithm == "passive" and "algorithm" not in local
    with pytest.raises(ParamError, match=r"unknown parameter; did you mean 'controller\.algorithm'"):
        prevalidate("controller", RosArgs([CONFIG], {}, {"controller": {"algorithm": "passive"}}))
    with pytest.raises(ParamError, match="unknown parameter"):
        prevalidate("road_profile", RosArgs([CONFIG], {"sched_fifo_prio": 3}))
