"""A node's command line: ``--ros-args`` parsing and the validation of its parameters before ``rclpy.init``.

rclpy reports a bad parameter value as a traceback; this checks the params files and ``-p``
overrides with the core loader first, so that a bad value is one line naming the file, the
parameter and what is allowed (exit code 2).  No rclpy here: ``run_graph`` uses it too.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from halfcar_ros.core.params import (
    ROS_BUILTIN_PARAMETERS,
    SPECS,
    ParamError,
    Params,
    closest_name,
    params_from_mapping,
    read_params_sections,
)
from halfcar_ros.nodes.local_params import check_local, local_specs

COMMAND_LINE = "<command line>"
COMMAND_LINE_P = "<command line -p>"


@dataclass
class RosArgs:
    """What this package reads from ``--ros-args``: params files and ``-p name:=value`` overrides."""

    params_files: list[str] = field(default_factory=list)
    overrides: dict[str, object] = field(default_factory=dict)
    #: ``-p node:name:=value`` overrides, by node name
    node_overrides: dict[str, dict[str, object]] = field(default_factory=dict)


def parse_ros_args(argv: Sequence[str]) -> RosArgs:
    """Find ``--params-file FILE`` and ``-p|--param [node:]name:=value`` inside ``--ros-args`` sections.

    Values are parsed as YAML, as rcl does (``3`` is an integer, ``3.0`` a double).  The nodes take
    no arguments of their own but ``-h``/``--help``: any other argument outside ``--ros-args``
    (``argv[0]`` aside) is a :class:`ParamError`, not silently ignored.
    """
    out = RosArgs()
    in_ros = False
    i = 1
    args = list(argv)
    while i < len(args):
        arg = args[i]
        if arg == "--ros-args":
            in_ros = True
        elif arg == "--":
            in_ros = False
        elif not in_ros and arg not in ("-h", "--help"):
            raise ParamError(
                COMMAND_LINE,
                "",
                f"unknown argument '{arg}'; allowed: -h/--help, and after --ros-args: --params-file FILE, "
                "-p [node:]name:=value",
            )
        elif in_ros and arg in ("--params-file", "-p", "--param") and i + 1 == len(args):
            raise ParamError(COMMAND_LINE, arg, "nothing after it; allowed: --params-file FILE, -p name:=value")
        elif in_ros and arg == "--params-file":
            out.params_files.append(args[i + 1])
            i += 1
        elif in_ros and arg in ("-p", "--param"):
            name, sep, text = args[i + 1].partition(":=")
            if not sep or not text:
                raise ParamError(COMMAND_LINE, args[i + 1], "expected -p name:=value (a value after :=)")
            node, colon, param = name.rpartition(":")
            if colon:
                out.node_overrides.setdefault(node, {})[param] = parse_value(text)
            else:
                out.overrides[name] = parse_value(text)
            i += 1
        i += 1
    return out


def parse_value(text: str) -> object:
    """A ``-p name:=value`` value as rcl types it: YAML, and ``1e-07`` (no dot) is a double too."""
    if text == "":
        return ""
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        return text
    if isinstance(value, str):
        try:
            return float(text)
        except ValueError:
            return value
    return value


def format_override(value: object) -> str:
    """A parameter value as ``-p name:=value`` text that rcl types the same way (doubles keep a dot)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        text = repr(value)
        return text if any(c in text for c in ".einf") else text + ".0"
    return str(value)


def help_requested(args: Sequence[str]) -> bool:
    """``-h``/``--help`` among the executable's own arguments (before ``--ros-args``)."""
    own = args[1 : list(args).index("--ros-args")] if "--ros-args" in args else args[1:]
    return "-h" in own or "--help" in own


def merged_values(node_name: str, ros_args: RosArgs) -> dict[str, tuple[object, str]]:
    """``{name: (value, where it came from)}`` as rcl applies them to ``node_name``.

    rcl's precedence: the node's own values (its section of each params file, then
    ``-p node:name:=value``) win over the wildcard ones (``/**`` of each file, then
    ``-p name:=value``); within each, later wins.  ROS's own parameters are left out.
    """
    wildcard: dict[str, tuple[object, str]] = {}
    specific: dict[str, tuple[object, str]] = {}
    for path in ros_args.params_files:
        sections = read_params_sections(path)
        wildcard.update((name, (value, path)) for name, value in sections.get("/**", {}).items())
        specific.update((name, (value, path)) for name, value in sections.get(node_name, {}).items())
    wildcard.update((name, (value, COMMAND_LINE_P)) for name, value in ros_args.overrides.items())
    specific.update(
        (name, (value, COMMAND_LINE_P)) for name, value in ros_args.node_overrides.get(node_name, {}).items()
    )
    return {name: entry for name, entry in {**wildcard, **specific}.items() if name not in ROS_BUILTIN_PARAMETERS}


def prevalidate(
    node_name: str, ros_args: RosArgs, special: Mapping[str, Callable[[object, str], object]] | None = None
) -> tuple[Params, dict[str, object]]:
    """Validate the params files and overrides as rclpy will apply them; raise ``ParamError``.

    Each value is checked against its spec, naming the file (or the command line) it came from;
    a name in ``special`` (a parameter that is not a scalar, e.g. the player's ``topics``) by its
    own check.  A relative ``road.csv_path`` is resolved against the directory of the file that
    sets it.  Returns the core parameters and the node-local values.
    """
    merged = merged_values(node_name, ros_args)
    own = local_specs(node_name)
    flat: dict[str, object] = {}
    local: dict[str, object] = {}
    for name, (value, src) in merged.items():
        if special is not None and name in special:
            local[name] = special[name](value, src)
        elif name in own:
            local[name] = check_local(own[name], value, src)
        elif name in SPECS:
            flat[name] = SPECS[name].check(value, src)
        else:
            hint = closest_name(name, [*SPECS, *own])
            raise ParamError(
                src, name, "unknown parameter" + (f"; did you mean '{hint}'?" if hint else "; see doc/parameters.md")
            )
    base_dir: Path | None = None
    csv = merged.get("road.csv_path")
    if csv is not None and csv[1] != COMMAND_LINE_P:
        base_dir = Path(csv[1]).resolve().parent
    source = ros_args.params_files[-1] if ros_args.params_files else (COMMAND_LINE_P if merged else "<defaults>")
    return params_from_mapping(flat, source, base_dir=base_dir), local
