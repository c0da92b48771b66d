"""In-process graph: the four nodes in one Context and one EventsExecutor, lockstep, equal the offline run.

The offline ``simulate`` run (same parameters, same discretisation) is the oracle: every field of
every ``/halfcar/state`` message (received by an ordinary deserialising subscriber) must equal it
to 1e-9, and so must the power, command and controller-state messages.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from halfcar_ros.core.params import load_params
from halfcar_ros.core.simulation import simulate
from halfcar_ros.nodes.inprocess import run_inprocess
from halfcar_ros.topics import COMMAND, CONTROLLER_STATE, POWER, STATE

CONFIG = str(Path(__file__).resolve().parents[2] / "config" / "halfcar.yaml")
DOMAINS = {"passive": 61, "conventional": 62, "composite": 63}


@pytest.mark.parametrize("algorithm", ["passive", "conventional", "composite"])
def test_lockstep_graph_equals_offline_simulation(algorithm: str) -> None:
    overrides = {"sim.duration": 2.0, "controller.algorithm": algorithm, "sim.mode": "lockstep"}
    result = run_inprocess(CONFIG, overrides, domain_id=DOMAINS[algorithm], timeout_s=90.0)
    assert result.exit_codes == {name: 0 for name in result.exit_codes}, result.summaries
    assert result.collector_errors == []
    reference = simulate(load_params(CONFIG, overrides=overrides))
    n = reference.params.sim.steps
    assert n == 2000
    for layout, rows in ((STATE, n + 1), (POWER, n + 1), (COMMAND, n), (CONTROLLER_STATE, n)):
        got = result.topics[layout.name]
        want = reference.topics[layout.name]
        assert got.shape == (rows, layout.size), f"{layout.name}: {got.shape}"
        np.testing.assert_array_equal(got[:, 1], np.arange(rows), err_msg=f"{layout.name}: step order")
        np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-9, err_msg=layout.name)
    # the run actually moved, and nothing was rejected
    assert np.ptp(result.topics[STATE.name][:, STATE.index("z_c")]) > 1e-3
    for name, summary in result.summaries.items():
        assert summary["rejected"] == 0, name
    assert result.summaries["plant_simulator"]["steps_done"] == n


def test_a_lockstep_run_longer_than_the_road_preload_equals_offline_simulation() -> None:
    """Beyond the preload the road rows come in bursts while the plant steps: the states still
    equal the offline run's, and the plant reports the two phases' step times."""
    from halfcar_ros.topics import ROAD_PRELOAD_ROWS

    steps = ROAD_PRELOAD_ROWS + 1500
    overrides = {"sim.duration": steps / 1000.0, "controller.algorithm": "composite", "sim.mode": "lockstep"}
    result = run_inprocess(CONFIG, overrides, domain_id=60, timeout_s=120.0)
    assert result.exit_codes == {name: 0 for name in result.exit_codes}, result.summaries
    reference = simulate(load_params(CONFIG, overrides=overrides))
    assert reference.params.sim.steps == steps
    got = result.topics[STATE.name]
    assert got.shape == (steps + 1, STATE.size)
    np.testing.assert_allclose(got, reference.topics[STATE.name], rtol=0.0, atol=1e-9)
    plant = result.summaries["plant_simulator"]
    road = result.summaries["road_profile"]
    assert (plant["rejected"], road["rows_published"], road["steps_done"]) == (0, steps + 1, steps)
    assert plant["step_time_us_preloaded"] > 0 and plant["step_time_us_beyond_preload"] > 0
