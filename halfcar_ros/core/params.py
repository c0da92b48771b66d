"""Parameters, the public face: one schema for the whole package, typed dataclasses, validation, params files.

Every parameter is defined once, in :data:`SCHEMA`, with its default, unit, description and the
values it allows.  The same schema is used by

* the offline core (:func:`load_params` reads a ROS 2 params file),
* the rclpy nodes (they declare each parameter with a descriptor built from its spec),
* the parameter table of doc/parameters.md (``python -m halfcar_ros.core.params --markdown``).

Parameter names are dotted ROS 2 names (``vehicle.M``); in a params file they are written nested::

    /**:
      ros__parameters:
        vehicle:
          M: 1100.0

Types follow ROS 2 strictly: rclpy does not coerce ``3`` to ``3.0`` for a double parameter, so
neither does this loader (the error says how to write it).  A bad value raises
:class:`ParamError`, whose text is one line naming the file, the parameter, the value and what is
allowed; the command-line entry points turn it into exit code 2.

Where each part lives: :mod:`~halfcar_ros.core.param_spec` (one spec, :class:`ParamError`),
:mod:`~halfcar_ros.core.param_schema` (:data:`SCHEMA`), :mod:`~halfcar_ros.core.param_groups`
(the dataclasses), :mod:`~halfcar_ros.core.param_validation` and :mod:`~halfcar_ros.core.params_file`.
This module re-exports them, so ``from halfcar_ros.core.params import ...`` reaches everything.
"""

from __future__ import annotations

from halfcar_ros.core.param_groups import (
    ControllerParams,
    FloatLike,
    InitialState,
    Params,
    RoadParams,
    SimParams,
    VehicleParams,
)
from halfcar_ros.core.param_schema import (
    ADAPTIVE_ALGORITHMS,
    ALGORITHMS,
    CSV_ABSCISSAE,
    ISO_CLASSES,
    LIVE_PARAMETERS,
    MODES,
    PAPER_ALGORITHMS,
    REGRESSIONS,
    ROAD_TYPES,
    SCHEMA,
    SPECS,
    markdown_table,
)
from halfcar_ros.core.param_spec import ParamError, ParamSpec, ParamValue, closest_name
from halfcar_ros.core.param_validation import (
    MIN_COMMAND_TIMEOUT_STEPS,
    defaults,
    live_change,
    params_from_mapping,
)
from halfcar_ros.core.params_file import (
    NODE_NAMES,
    ROS_BUILTIN_PARAMETERS,
    dump_params_yaml,
    load_params,
    read_params_file,
    read_params_sections,
)

__all__ = [
    "ADAPTIVE_ALGORITHMS",
    "ALGORITHMS",
    "CSV_ABSCISSAE",
    "ISO_CLASSES",
    "LIVE_PARAMETERS",
    "MIN_COMMAND_TIMEOUT_STEPS",
    "MODES",
    "NODE_NAMES",
    "PAPER_ALGORITHMS",
    "REGRESSIONS",
    "ROAD_TYPES",
    "ROS_BUILTIN_PARAMETERS",
    "SCHEMA",
    "SPECS",
    "ControllerParams",
    "FloatLike",
    "InitialState",
    "ParamError",
    "ParamSpec",
    "ParamValue",
    "Params",
    "RoadParams",
    "SimParams",
    "VehicleParams",
    "closest_name",
    "defaults",
    "dump_params_yaml",
    "live_change",
    "load_params",
    "markdown_table",
    "params_from_mapping",
    "read_params_file",
    "read_params_sections",
]

if __name__ == "__main__":  # pragma: no cover - documentation helper
    import sys

    if "--markdown" in sys.argv:
        print(markdown_table())
    else:
        print(dump_params_yaml(defaults()))
