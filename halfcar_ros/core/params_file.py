"""ROS 2 params files: reading their sections, loading them into :class:`Params`, writing one.

Parameter names are dotted ROS 2 names (``vehicle.M``); in a params file they are written nested::

    /**:
      ros__parameters:
        vehicle:
          M: 1100.0
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from halfcar_ros.core.param_groups import Params
from halfcar_ros.core.param_spec import ParamError, closest_name
from halfcar_ros.core.param_validation import params_from_mapping

#: Node names that may have their own section in a params file (besides ``/**``).
NODE_NAMES: tuple[str, ...] = (
    "road_profile",
    "plant_simulator",
    "controller",
    "power_monitor",
    "recorder",
    "bag_player",
    "simulate",
)


def read_params_sections(path: str | Path) -> dict[str, dict[str, object]]:
    """The sections of a ROS 2 params file, each flattened to ``{dotted name: value}`` (unvalidated values).

    Keys: ``/**`` and the node names of :data:`NODE_NAMES` that the file has (a leading ``/`` is
    dropped).  The file's structure is checked: :class:`ParamError` names what is wrong.
    """
    source = str(path)
    file = Path(path)
    if not file.is_file():
        raise ParamError(source, "", "params file not found" if not file.exists() else "params path is not a file")
    try:
        document = yaml.safe_load(file.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise ParamError(source, "", f"malformed YAML{where}: {problem}") from None
    except UnicodeDecodeError:
        raise ParamError(source, "", "not a text (UTF-8) file") from None
    if document is None:
        raise ParamError(source, "", "empty params file; expected '/**: {ros__parameters: {...}}'")
    if not isinstance(document, dict):
        raise ParamError(source, "", "top level must be a mapping of node names ('/**' or a node name) to sections")
    sections: dict[str, dict[str, object]] = {}
    for key, section in document.items():
        name = str(key).lstrip("/") if str(key) != "/**" else "/**"
        if name not in ("/**", *NODE_NAMES):
            hint = closest_name(name, list(NODE_NAMES))
            raise ParamError(
                source,
                "",
                f"unknown node section '{key}'; allowed: /**, {', '.join(NODE_NAMES)}"
                + (f" (did you mean '{hint}'?)" if hint else ""),
            )
        if not isinstance(section, dict) or "ros__parameters" not in section:
            raise ParamError(source, "", f"section '{key}' must contain 'ros__parameters:'")
        body = section["ros__parameters"]
        if body is None:
            body = {}
        if not isinstance(body, dict):
            raise ParamError(source, "", f"'{key}.ros__parameters' must be a mapping of parameter names to values")
        sections.setdefault(name, {}).update(_flatten(body, "", source))
    return sections


def read_params_file(path: str | Path, node: str | None = None) -> dict[str, object]:
    """Read a ROS 2 params file into ``{dotted name: value}`` (unvalidated).

    Sections: ``/**`` applies to every node; a node name (optionally with a leading ``/``) to
    that node.  With ``node`` given, ``/**`` then that node's section are merged; without, ``/**``
    then every node section in :data:`NODE_NAMES` order (the offline simulation is all nodes).
    """
    sections = read_params_sections(path)
    order = ["/**"] + ([node] if node is not None else list(NODE_NAMES))
    merged: dict[str, object] = {}
    for name in order:
        merged.update(sections.get(name, {}))
    return merged


def _flatten(tree: Mapping[Any, Any], prefix: str, source: str) -> dict[str, object]:
    out: dict[str, object] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flatten(value, name + ".", source))
        elif isinstance(value, list):
            raise ParamError(source, name, f"got a list {value!r}; allowed: a single value")
        else:
            out[name] = value
    return out


# ROS 2 node parameters that rclpy itself declares; a params file may set them.
ROS_BUILTIN_PARAMETERS: frozenset[str] = frozenset({"use_sim_time", "start_type_description_service"})


def load_params(
    path: str | Path, node: str | None = None, overrides: Mapping[str, object] | None = None, runnable: bool = True
) -> Params:
    """Read and validate a ROS 2 params file (see :func:`read_params_file`); ``overrides`` win.

    ``runnable=False``: the parameters of a recorded run, without the checks a run to come needs."""
    values = read_params_file(path, node)
    for builtin in ROS_BUILTIN_PARAMETERS:
        values.pop(builtin, None)
    if overrides:
        values.update(overrides)
    return params_from_mapping(values, str(path), base_dir=Path(path).resolve().parent, runnable=runnable)


def dump_params_yaml(params: Params) -> str:
    """Render ``params`` as a ROS 2 params file (``/**`` section, nested names)."""
    tree: dict[str, Any] = {}
    for name, value in params.flat().items():
        node = tree
        *parents, leaf = name.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return yaml.safe_dump({"/**": {"ros__parameters": tree}}, sort_keys=False)
