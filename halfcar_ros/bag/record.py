"""Recording an offline run (``simulate``) through the same :class:`BagWriter` the recorder node uses.

Bag time stamps of an offline run are the simulation time: ``log_time = round(t_k * 1e9)`` ns
(``t_k = k h``).  Per step the messages are written in the order the graph produces them:
``/clock``, ``/halfcar/road``, ``/halfcar/state``, ``/halfcar/power``, then ``/halfcar/command`` and
``/halfcar/controller_state`` (these exist for k < N only).  ``custom_data`` carries the package
version, the parameters (params-file YAML), the controller, the mode and the road type.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from halfcar_ros.bag.metadata import QosProfile, run_custom_data
from halfcar_ros.bag.writer import BagWriter, check_output_dir
from halfcar_ros.core.params import dump_params_yaml
from halfcar_ros.topics import CLOCK_TOPIC, CLOCK_TYPE, FLOAT64_MULTI_ARRAY, GRAPH_QOS, LAYOUTS, encode_clock

if TYPE_CHECKING:
    from halfcar_ros.core.simulation import RunResult

__all__ = ["RUN_TOPIC_ORDER", "check_output_dir", "write_run", "write_topic_rows"]

#: Write order of the topics within one step (as the graph publishes them).
RUN_TOPIC_ORDER = (
    "/halfcar/road",
    "/halfcar/state",
    "/halfcar/power",
    "/halfcar/command",
    "/halfcar/controller_state",
)


def write_topic_rows(
    out: str | os.PathLike[str],
    topics: Mapping[str, npt.NDArray[np.float64]],
    custom_data: Mapping[str, str] | None = None,
    clock: bool = True,
) -> Path:
    """Write ``{topic: (n, size) rows}`` (layouts of :mod:`halfcar_ros.topics`) as a bag, step by step.

    Rows are matched across topics by their step index ``k`` (field 1); the time stamp of every
    message is its own ``t`` (field 0).  With ``clock``, a ``/clock`` message at ``t`` precedes the
    messages of each step of the first topic.
    """
    order = [name for name in RUN_TOPIC_ORDER if name in topics] + sorted(set(topics) - set(RUN_TOPIC_ORDER))
    encoded: dict[str, list[bytes]] = {}
    stamps: dict[str, list[int]] = {}
    steps: dict[str, list[int]] = {}
    times: dict[str, list[float]] = {}
    for name in order:
        rows = np.asarray(topics[name], dtype=np.float64)
        layout = LAYOUTS[name]
        encoded[name] = layout.encode_many(rows)
        stamps[name] = np.rint(rows[:, 0] * 1e9).astype(np.int64).tolist() if len(rows) else []
        steps[name] = rows[:, 1].astype(np.int64).tolist() if len(rows) else []
        times[name] = rows[:, 0].tolist()
    spec = GRAPH_QOS["lockstep"]  # the offline loop is the lockstep graph: record the QoS it offers
    qos = QosProfile(history=spec.history, depth=spec.depth, reliability=spec.reliability, durability=spec.durability)
    with BagWriter(out, custom_data=custom_data) as bag:
        if clock:
            bag.add_topic(CLOCK_TOPIC, CLOCK_TYPE, qos=qos)
        for name in order:
            bag.add_topic(name, FLOAT64_MULTI_ARRAY, qos=qos)
        # merge by step index: every topic's rows are sorted by k
        cursors = dict.fromkeys(order, 0)
        all_steps = sorted({k for name in order for k in steps[name]})
        write = bag.write
        for k in all_steps:
            first = True
            for name in order:
                i = cursors[name]
                ks = steps[name]
                while i < len(ks) and ks[i] == k:
                    if first and clock:
                        write(CLOCK_TOPIC, stamps[name][i], encode_clock(times[name][i]))
                    first = False
                    write(name, stamps[name][i], encoded[name][i])
                    i += 1
                cursors[name] = i
    return Path(out)


def write_run(result: RunResult, out: str | os.PathLike[str], mode: str = "offline") -> Path:
    """Record an offline :class:`~halfcar_ros.core.simulation.RunResult` to the bag directory ``out``.

    All or nothing: interrupted or failing half way (Ctrl-C, a full disk), the folder is removed,
    so no bag of part of the run is left that looks complete.
    """
    check_output_dir(out)
    params = result.params
    custom = run_custom_data(
        params_yaml=dump_params_yaml(params),
        controller=params.controller.algorithm,
        mode=mode,
        road=params.road.type,
    )
    try:
        return write_topic_rows(out, result.topics, custom_data=custom)
    except BaseException:
        shutil.rmtree(out, ignore_errors=True)
        raise
