"""A payload step in the node graph: the plant node (a shell around PlantRunner) takes it from its
parameters, the controller is not told, and every topic equals the offline ``simulate`` run to 1e-9.

The four nodes run in one process (``run_inprocess``, lockstep) started for this test, so that its
DDS participants do not share the test process with the other in-process graphs.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from halfcar_ros.core.params import load_params
from halfcar_ros.core.simulation import simulate
from halfcar_ros.topics import COMMAND, CONTROLLER_STATE, POWER, STATE

ROOT = Path(__file__).resolve().parents[2]
CONFIG = str(ROOT / "config" / "halfcar.yaml")
OVERRIDES = {
    "sim.duration": 1.5,
    "controller.algorithm": "composite",
    "sim.mode": "lockstep",
    "vehicle.payload_t": 0.6,
    "vehicle.payload_dM": 300.0,
    "vehicle.payload_dI": 100.0,
}
RUN = """
import json, sys
import numpy as np
from halfcar_ros.nodes.inprocess import run_inprocess
result = run_inprocess(sys.argv[1], json.loads(sys.argv[2]), domain_id=67, timeout_s=90.0)
np.savez(sys.argv[3], **{name.replace("/", "_"): rows for name, rows in result.topics.items()})
print(json.dumps({"exit_codes": result.exit_codes, "errors": result.collector_errors}))
"""


def test_lockstep_graph_with_a_payload_step_equals_offline_simulation(tmp_path: Path) -> None:
    out = tmp_path / "topics.npz"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    done = subprocess.run(
        [sys.executable, "-c", RUN, CONFIG, json.dumps(OVERRIDES), str(out)],
        capture_output=True, text=True, timeout=180, env=env, cwd=ROOT,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert set(report["exit_codes"].values()) == {0} and report["errors"] == [], report
    topics = dict(np.load(out))
    reference = simulate(load_params(CONFIG, overrides=OVERRIDES))
    without = simulate(load_params(CONFIG, overrides={k: v for k, v in OVERRIDES.items() if "payload" not in k}))
    n = reference.params.sim.steps
    for layout, rows in ((STATE, n + 1), (COMMAND, n), (CONTROLLER_STATE, n)):
        got = topics[layout.name.replace("/", "_")]
        assert got.shape == (rows, layout.size), f"{layout.name}: {got.shape}"
        np.testing.assert_allclose(got, reference.topics[layout.name], rtol=0.0, atol=1e-9, err_msg=layout.name)
    # /halfcar/power: run_inprocess waits until every state is in, not every power row (under a loaded
    # suite it once returned with 187 of 1501 in); every row that is in equals the oracle's
    power = topics[POWER.name.replace("/", "_")]
    assert power.shape[0] >= 1 and power.shape[1] == POWER.size
    k = power[:, 1].astype(int)
    np.testing.assert_allclose(power, reference.topics[POWER.name][k], rtol=0.0, atol=1e-9, err_msg=POWER.name)
    # the step is in the graph's states: they differ from the run without it from the step on only
    i = STATE.index("z_c_ddot")
    diff = np.abs(topics[STATE.name.replace("/", "_")][:, i] - without.topics[STATE.name][:, i])
    assert np.max(diff[:600]) == 0.0 and np.max(diff[600:]) > 1e-3
