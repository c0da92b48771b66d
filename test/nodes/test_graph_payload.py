"""A payload step in the node graph: the plant node (a shell around PlantRunner) takes it from its
parameters, the controller is not told, and every topic equals the offline ``simulate`` run to 1e-9."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from halfcar_ros.core.params import load_params
from halfcar_ros.core.simulation import simulate
from halfcar_ros.nodes.inprocess import run_inprocess
from halfcar_ros.topics import COMMAND, CONTROLLER_STATE, POWER, STATE

CONFIG = str(Path(__file__).resolve().parents[2] / "config" / "halfcar.yaml")


def test_lockstep_graph_with_a_payload_step_equals_offline_simulation() -> None:
    overrides = {
        "sim.duration": 1.5,
        "controller.algorithm": "composite",
        "sim.mode": "lockstep",
        "vehicle.payload_t": 0.6,
        "vehicle.payload_dM": 300.0,
        "vehicle.payload_dI": 100.0,
    }
    result = run_inprocess(CONFIG, overrides, domain_id=67, timeout_s=90.0)
    assert result.exit_codes == {name: 0 for name in result.exit_codes}, result.summaries
    reference = simulate(load_params(CONFIG, overrides=overrides))
    without = simulate(load_params(CONFIG, overrides={k: v for k, v in overrides.items() if "payload" not in k}))
    n = reference.params.sim.steps
    for layout, rows in ((STATE, n + 1), (POWER, n + 1), (COMMAND, n), (CONTROLLER_STATE, n)):
        got = result.topics[layout.name]
        assert got.shape == (rows, layout.size), f"{layout.name}: {got.shape}"
        np.testing.assert_allclose(got, reference.topics[layout.name], rtol=0.0, atol=1e-9, err_msg=layout.name)
    # the step is in the graph's states: they differ from the run without it from the step on only
    i = STATE.index("z_c_ddot")
    diff = np.abs(result.topics[STATE.name][:, i] - without.topics[STATE.name][:, i])
    assert np.max(diff[:600]) == 0.0 and np.max(diff[600:]) > 1e-3
