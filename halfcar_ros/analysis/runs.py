"""A run to analyse: its topics as arrays, its parameters, controller and where it came from.

The controller's label is decided by :mod:`halfcar_ros.analysis.identity` from what the bag says
(the controller's own announcement, else the recorded publishers of ``/halfcar/command``); live
parameter changes are read from the recorded ``/halfcar/status`` events.

Runs come from bags (:func:`load_run`, through :func:`halfcar_ros.bag.reader.load_bag`) or from
memory (:func:`run_from_fields`, e.g. an offline :class:`~halfcar_ros.core.simulation.RunResult`
or a synthetic run in a test).  Parameters are the nodes' own, as each announced them on
``/halfcar/parameters`` (:data:`~halfcar_ros.topics.PARAMETERS_TOPIC`): the plant's for the vehicle,
road and sim, the controller's for ``controller.*``, every difference between nodes a note.  A bag
without that topic is analysed with the parameters in its ``custom_data`` (the params-file YAML the
recorder stored), one without either with the defaults, and the report says so.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from halfcar_ros.analysis.identity import Announcement, identify, is_builtin
from halfcar_ros.analysis.live_changes import change_note, parameter_changes
from halfcar_ros.bag.metadata import KEY_COMMAND_PUBLISHERS, parse_publishers
from halfcar_ros.core.params import ParamError, Params, defaults, load_params
from halfcar_ros.topics import CLOCK_TYPE, FLOAT64_MULTI_ARRAY, PARAMETERS_TOPIC, STATUS_TOPIC

Fields = dict[str, npt.NDArray[np.float64]]

#: custom_data keys written by the recorder (halfcar_ros.bag.metadata), and the short forms.
_PARAMS_KEYS = ("halfcar_ros.params", "params")
_CONTROLLER_KEYS = ("halfcar_ros.controller", "controller")
_MODE_KEYS = ("halfcar_ros.mode", "mode")
_VERSION_KEYS = ("halfcar_ros.version", "version")


@dataclass
class Run:
    """One run: ``topics[topic][field]`` arrays, its parameters and labels."""

    name: str
    source: str
    params: Params
    topics: dict[str, Fields]
    controller: str
    mode: str = ""
    version: str = ""
    notes: list[str] = field(default_factory=list)
    #: realtime: why the run is not a run of its controller (:func:`~halfcar_ros.analysis.run_checks.degradation`)
    degraded: list[str] = field(default_factory=list)
    #: live parameter changes during the run (``parameter_changed`` events: name, old, new, t, k, node)
    parameter_changes: list[dict[str, Any]] = field(default_factory=list)

    @property
    def builtin(self) -> bool:
        """Whether the run's controller is one of this package's laws (the claims are about those)."""
        return is_builtin(self.controller)

    def has(self, topic: str) -> bool:
        return topic in self.topics and bool(self.topics[topic]) and next(iter(self.topics[topic].values())).size > 0


def _first(mapping: Mapping[str, str], keys: tuple[str, ...]) -> str:
    for key in keys:
        if mapping.get(key):
            return str(mapping[key])
    return ""


def params_from_yaml_text(text: str, source: str) -> tuple[Params, list[str]]:
    """Validate a params-file text stored in a bag.  Returns (params, notes).

    A CSV road whose file is not on this machine is analysed as recorded (the road samples are in the
    bag); its parameters are then validated with ``road.type = flat`` and a note says so.
    """
    notes: list[str] = []
    with tempfile.TemporaryDirectory(prefix="halfcar_analyze_") as tmp:
        path = Path(tmp) / "params.yaml"
        path.write_text(text, encoding="utf-8")
        try:
            params = load_params(path, runnable=False)
        except ParamError as exc:
            if exc.param != "road.csv_path":
                raise ParamError(source, exc.param, f"stored parameters invalid: {exc.message}") from None
            params = load_params(path, overrides={"road.type": "flat", "road.csv_path": ""}, runnable=False)
            notes.append(
                f"road CSV file not found here ({exc.message}); analysed with the road samples in the bag, "
                "its parameters shown with road.type flat"
            )
    return replace(params, source=source), notes


def run_from_fields(
    topics: Mapping[str, Mapping[str, Any]],
    params: Params,
    name: str | None = None,
    source: str = "<memory>",
    controller: str | None = None,
    mode: str = "",
) -> Run:
    """A run from ``{topic: {field: array}}`` in memory."""
    arrays: dict[str, Fields] = {
        topic: {k: np.asarray(v, dtype=np.float64) for k, v in fields.items()} for topic, fields in topics.items()
    }
    algorithm = controller or params.controller.algorithm
    return Run(
        name=name or algorithm,
        source=source,
        params=params,
        topics=arrays,
        controller=algorithm,
        mode=mode,
    )


def load_run(path: str | os.PathLike[str]) -> Run:
    """Load a bag directory (or ``.mcap`` file) as a :class:`Run`.  Bag errors propagate (one-line messages)."""
    from halfcar_ros.bag.reader import load_bag

    bag = load_bag(path)
    custom = dict(bag.custom_data)
    notes: list[str] = []
    text = _first(custom, _PARAMS_KEYS)
    if text:
        params, notes = params_from_yaml_text(text, f"{path} (custom_data)")
    else:
        params = defaults()
        notes.append("the bag carries no parameters: analysed with the defaults")
    announcements = _announcements(bag.topics.get(PARAMETERS_TOPIC, {}).get("data", ()), str(path), notes)
    who = identify(
        announcements,
        parse_publishers(custom.get(KEY_COMMAND_PUBLISHERS)),
        _first(custom, _MODE_KEYS),
        _first(custom, _CONTROLLER_KEYS),
    )
    notes.extend(who.notes)
    announced = {a.role: a.params for a in announcements if a.params is not None and a.role != "controller"}
    if who.announcement is not None and who.announcement.params is not None:
        announced["controller"] = who.announcement.params
    if announced:
        params = _params_of_the_nodes(announced, params if text else None, notes)
    if who.builtin and who.label != params.controller.algorithm:
        params = params.with_values(runnable=False, **{"controller.algorithm": who.label})
    if not who.builtin:
        own = who.announcement is not None and who.announcement.params is not None
        notes.append(
            f"{who.label} is not one of halfcar_ros's laws: every metric is computed, no claim is decided on it"
            + ("" if own else "; its controller.* parameters are not known (those shown are the params file's)")
        )
    # Numeric topics only (Float64MultiArray layouts and /clock); text topics such as /halfcar/status
    # are events, not signals.
    topics: dict[str, Fields] = {
        topic: {k: np.asarray(v, dtype=np.float64) for k, v in fields.items()}
        for topic, fields in bag.topics.items()
        if bag.msgtypes.get(topic) in (FLOAT64_MULTI_ARRAY, CLOCK_TYPE)
    }
    changes = parameter_changes(bag.topics.get(STATUS_TOPIC, {}).get("data", ()))
    notes.extend(change_note(change) for change in changes)
    return Run(
        name=who.label,
        source=str(path),
        params=params,
        topics=topics,
        controller=who.label,
        mode=_first(custom, _MODE_KEYS),
        version=_first(custom, _VERSION_KEYS),
        notes=notes,
        parameter_changes=changes,
    )


def _announcements(messages: Any, source: str, notes: list[str]) -> list[Announcement]:
    """The bag's ``PARAMETERS_TOPIC`` messages, each a node's :class:`Announcement` (in order).

    A graph node's carries its parameters (``params_yaml``); an external controller's may carry
    only its identity (``role: controller``, ``controller``: a label).
    """
    out: list[Announcement] = []
    for i, text in enumerate(messages):
        try:
            body = json.loads(str(text))
            node = str(body["node"])
            role = str(body.get("role") or node)
            node_params: Params | None = None
            if "params_yaml" in body or role != "controller":
                node_params, node_notes = params_from_yaml_text(
                    str(body["params_yaml"]), f"{source} ({PARAMETERS_TOPIC}, {node})"
                )
                notes.extend(note for note in node_notes if note not in notes)
        except (ValueError, KeyError, TypeError, AttributeError) as exc:  # ParamError is a ValueError
            detail = f": {exc}" if isinstance(exc, ParamError) else ""
            notes.append(f"{PARAMETERS_TOPIC} message {i} is not a node's parameters; ignored{detail}")
            continue
        out.append(Announcement(node, role, body, node_params))
    return out


#: whose announced parameters analysis takes (the first node present wins): for the truth
#: (vehicle, initial state, road, sim), and for ``controller.*``
_TRUTH_OWNERS = ("plant_simulator", "road_profile", "power_monitor", "controller")
_CONTROLLER_OWNERS = ("controller", "plant_simulator", "power_monitor", "road_profile")


def _listed(items: list[str], shown: int) -> str:
    """The first ``shown`` items, comma-separated, and how many more there are."""
    more = len(items) - shown
    return ", ".join(items[:shown]) + (f" and {more} more" if more > 0 else "")


def _params_of_the_nodes(announced: Mapping[str, Params], recorder: Params | None, notes: list[str]) -> Params:
    """The truth (vehicle, road, sim) from the plant's parameters, ``controller.*`` from the controller's.

    Each difference between nodes is a note: a controller whose model differs from the plant is an
    experiment of its own, and a recorder given other parameters than the nodes is a mistake this
    corrects.
    """
    truth_owner = next((node for node in _TRUTH_OWNERS if node in announced), None)
    controller_owner = next((node for node in _CONTROLLER_OWNERS if node in announced), None)
    if truth_owner is None or controller_owner is None:  # none of the graph's nodes announced
        notes.append(f"{PARAMETERS_TOPIC} came from no node of the graph ({', '.join(sorted(announced))}); ignored")
        return recorder if recorder is not None else defaults()
    values = announced[truth_owner].flat()
    values.update(
        {key: value for key, value in announced[controller_owner].flat().items() if key.startswith("controller.")}
    )
    for node, node_params in sorted(announced.items()):
        if node == truth_owner:
            continue
        # controller.* is only the controller's business; the rest should agree with the plant
        differing = [
            f"{key} {value!r} ({truth_owner}: {values[key]!r})"
            for key, value in node_params.flat().items()
            if not key.startswith("controller.") and value != values[key]
        ]
        if differing:
            shown = _listed(differing, 4)
            notes.append(f"{node} ran with other parameters than {truth_owner}: {shown}; analysed with {truth_owner}'s")
    if recorder is not None:
        differing = sorted(key for key, value in recorder.flat().items() if values.get(key, value) != value)
        if differing:
            shown = _listed(differing, 5)
            notes.append(f"the recorder's parameters differ from the nodes' in {shown} (analysed with the nodes')")
    base = announced[truth_owner]
    return replace(base.with_values(runnable=False, **values), source=base.source)


def unique_names(runs: list[Run]) -> None:
    """Give runs distinct names: the controller if it is unique, else the bag's name, else both and a counter."""
    counts: dict[str, int] = {}
    for run in runs:
        counts[run.controller] = counts.get(run.controller, 0) + 1
    bag_names = [Path(run.source).name for run in runs]
    seen: set[str] = set()
    for run, bag in zip(runs, bag_names, strict=True):
        if counts[run.controller] == 1:
            name = run.controller
        elif bag and bag_names.count(bag) == 1 and bag not in counts:
            name = bag
        else:
            name = f"{run.controller} ({bag})"
        base, i = name, 2
        while name in seen:
            name = f"{base} #{i}"
            i += 1
        seen.add(name)
        run.name = name
