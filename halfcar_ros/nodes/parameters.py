"""Declaring a node's parameters on rclpy, with descriptors, and reading them back as validated core ``Params``.

Every node declares every parameter of :data:`halfcar_ros.core.params.SCHEMA` plus its own
(:mod:`halfcar_ros.nodes.local_params`) with a ``ParameterDescriptor``: the description with the
unit and what is allowed, a ``FloatingPointRange``/``IntegerRange`` where the schema has bounds,
``read_only``.  ``ros2 param describe`` shows them.  Only the controller's live parameters
(:data:`~halfcar_ros.nodes.local_params.LIVE_BY_NODE`) are declared writable; whether a change is
taken is the node's business (:mod:`halfcar_ros.nodes.live_params`: realtime only, validated).
"""

from __future__ import annotations

import sys
from collections.abc import Mapping
from pathlib import Path

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.node import Node
from rclpy.parameter import Parameter

from halfcar_ros.core.params import SCHEMA, Params, ParamSpec, ParamValue, params_from_mapping
from halfcar_ros.nodes.local_params import LIVE_BY_NODE, NODE_LOCAL, check_local, node_specs

_TYPES = {
    bool: ParameterType.PARAMETER_BOOL,
    int: ParameterType.PARAMETER_INTEGER,
    float: ParameterType.PARAMETER_DOUBLE,
    str: ParameterType.PARAMETER_STRING,
}


def descriptor_for(spec: ParamSpec, writable: bool = False) -> ParameterDescriptor:
    """The rclpy ``ParameterDescriptor`` of a parameter (unit, allowed values, ranges); read-only unless
    ``writable`` (a live parameter of the node that declares it: its range is in the description, and a
    value out of it is refused by the params file's own check, :mod:`~halfcar_ros.nodes.live_params`)."""
    unit = f" [{spec.unit}]" if spec.unit else ""
    live = "; settable during a realtime run" if writable else ""
    desc = ParameterDescriptor(
        name=spec.name,
        type=_TYPES[spec.kind],
        description=f"{spec.description}{unit}; allowed: {spec.allowed()}{live}",
        read_only=not writable,
    )
    if spec.choices is not None:
        desc.additional_constraints = "one of: " + ", ".join(repr(c) for c in spec.choices)
    if spec.kind is float and (spec.low is not None or spec.high is not None) and not writable:
        # ROS ranges are closed; open bounds (e.g. "> 0") are enforced by the core check.  A writable
        # one has none: rclpy would refuse a value out of it before the node's own check, in its words
        big = sys.float_info.max
        desc.floating_point_range = [
            FloatingPointRange(
                from_value=float(spec.low) if spec.low is not None else -big,
                to_value=float(spec.high) if spec.high is not None else big,
                step=0.0,
            )
        ]
    if spec.kind is int and (spec.low is not None or spec.high is not None):
        desc.integer_range = [
            IntegerRange(
                from_value=int(spec.low) if spec.low is not None else -(2**63),
                to_value=int(spec.high) if spec.high is not None else 2**63 - 1,
                step=1,
            )
        ]
    return desc


def declare_parameters(node: Node, node_name: str) -> None:
    """Declare every parameter of ``node_name`` on the rclpy ``node`` with its descriptor."""
    live = LIVE_BY_NODE.get(node_name, ())
    for spec in node_specs(node_name):
        node.declare_parameter(spec.name, spec.default, descriptor_for(spec, spec.name in live))


def params_from_node(
    node: Node, node_name: str, source: str, base_dir: Path | None = None
) -> tuple[Params, dict[str, ParamValue]]:
    """The node's validated core ``Params`` and its own parameters' values (``{name: value}``)."""
    values: dict[str, object] = {spec.name: node.get_parameter(spec.name).value for spec in SCHEMA}
    local: dict[str, ParamValue] = {}
    for spec in NODE_LOCAL.get(node_name, ()):
        local[spec.name] = check_local(spec, node.get_parameter(spec.name).value, source)
    return params_from_mapping(values, source, base_dir=base_dir), local


def flat_overrides(values: Mapping[str, ParamValue]) -> list[Parameter]:
    """rclpy ``Parameter`` objects for ``parameter_overrides`` (in-process tests)."""
    return [Parameter(name, value=value) for name, value in values.items()]
