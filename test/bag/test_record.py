"""Recording offline runs: write_topic_rows / write_run give the run's rows back, step by step, with /clock."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader

from halfcar_ros.bag.reader import load_bag
from halfcar_ros.bag.record import write_topic_rows
from halfcar_ros.bag.writer import BagError, check_output_dir
from halfcar_ros.topics import CLOCK_TOPIC, LAYOUTS


def _run_rows(n: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(7)
    rows = {}
    for name, layout in LAYOUTS.items():
        m = n if name in ("/halfcar/command", "/halfcar/controller_state") else n + 1
        r = rng.standard_normal((m, layout.size))
        r[:, 0] = np.arange(m) * 1e-3
        r[:, 1] = np.arange(m)
        rows[name] = r
    return rows


def test_rows_come_back_exactly_with_clock_and_step_order(tmp_path):
    rows = _run_rows(50)
    write_topic_rows(tmp_path / "run", rows, custom_data={"halfcar_ros.mode": "offline"})
    bag = load_bag(tmp_path / "run")
    for name, r in rows.items():
        assert np.array_equal(bag.rows[name], r), name
        assert np.array_equal(bag.timestamps[name], np.rint(r[:, 0] * 1e9).astype(np.int64))
    clock = bag.topics[CLOCK_TOPIC]
    ns = clock["sec"].astype(np.int64) * 10**9 + clock["nanosec"]
    assert np.array_equal(ns, np.rint(rows["/halfcar/state"][:, 0] * 1e9).astype(np.int64))  # one per step
    with open(tmp_path / "run" / "run_0.mcap", "rb") as f:
        order = [ch.topic for _s, ch, _m in make_reader(f).iter_messages(log_time_order=False)]
    step0 = ["/clock", "/halfcar/road", "/halfcar/state", "/halfcar/power", "/halfcar/command",
             "/halfcar/controller_state"]  # fmt: skip
    assert order[:6] == step0
    assert order[-4:] == ["/clock", "/halfcar/road", "/halfcar/state", "/halfcar/power"]  # step N: no command


def test_check_output_dir_refuses_existing(tmp_path):
    with pytest.raises(BagError, match="already exists"):
        check_output_dir(tmp_path)
    assert check_output_dir(tmp_path / "new") == tmp_path / "new"


def test_write_run_of_a_short_simulation(tmp_path):
    simulation = pytest.importorskip("halfcar_ros.core.simulation")
    from halfcar_ros.bag.record import write_run
    from halfcar_ros.core.params import defaults

    params = defaults().with_values(**{"sim.duration": 0.05})
    result = simulation.simulate(params)
    write_run(result, tmp_path / "sim", mode="offline")
    bag = load_bag(tmp_path / "sim")
    for name, r in result.topics.items():
        assert np.array_equal(bag.rows[name], r), name
    custom = bag.custom_data
    assert custom["halfcar_ros.mode"] == "offline"
    assert custom["halfcar_ros.controller"] == params.controller.algorithm
    assert yaml.safe_load(custom["halfcar_ros.params"])["/**"]["ros__parameters"]["sim"]["duration"] == 0.05
    assert bag.params().flat() == params.flat()  # the run's parameters come back validated
