"""The batch engine against the scalar core: every topic of every scenario of a random batch equal to
``simulate``'s to 1e-12 relative, and a diverging scenario stopped where the scalar plant stops."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from halfcar_ros.core import batch_kernel
from halfcar_ros.core.batch import run_batch, simulate_batch
from halfcar_ros.core.params import ISO_CLASSES, Params, defaults
from halfcar_ros.core.plant import PlantDivergedError
from halfcar_ros.core.simulation import simulate


def _random_scenarios(rng: np.random.Generator, csv: Path, count: int) -> list[Params]:
    out = []
    for _ in range(count):
        road = str(rng.choice(["sine", "bump", "iso8608", "csv", "flat"]))
        values: dict[str, object] = {
            "road.type": road,
            "controller.algorithm": str(rng.choice(["passive", "conventional", "composite", "skyhook"])),
            "controller.regression": str(rng.choice(["increment", "filtered", "accelerometer"])),
            "sim.duration": float(rng.choice([0.4, 0.6])),
            "sim.substeps": int(rng.choice([1, 1, 2])),
            "vehicle.M": float(rng.uniform(900.0, 1500.0)),
            "vehicle.I": float(rng.uniform(400.0, 800.0)),
            "controller.M_hat_0": float(rng.uniform(950.0, 1400.0)),
            "controller.gamma_1": float(10 ** rng.uniform(-5, -2)),
            "controller.k_2": float(rng.uniform(3.0, 30.0)),
            "road.speed": float(rng.uniform(5.0, 30.0)),
            "initial.z_c": float(rng.uniform(-0.03, 0.03)),
        }
        if road == "iso8608":
            values["road.iso_class"] = str(rng.choice(ISO_CLASSES[:5]))
            values["road.iso_seed"] = int(rng.integers(0, 1000))
        if road == "csv":
            values["road.csv_path"] = str(csv)
        if rng.random() < 0.5:
            values.update({"vehicle.payload_t": float(rng.uniform(0.0, 0.5)), "vehicle.payload_dM": 250.0})
        if rng.random() < 0.3:
            values.update({"vehicle.damper_asymmetric": True, "vehicle.c_f_comp": 800.0, "vehicle.k_nr": 1.0e6})
        if rng.random() < 0.3:
            values["vehicle.u_max"] = 300.0  # saturating
        out.append(defaults().with_values(**values))  # type: ignore[arg-type]
    return out


def test_every_scenario_of_a_random_batch_equals_the_scalar_core(tmp_path: Path) -> None:
    csv = tmp_path / "road.csv"
    t = np.linspace(0.0, 0.5, 51)
    csv.write_text("t,z\n" + "\n".join(f"{a:.3f},{0.02 * np.sin(9 * a) * a:.6f}" for a in t) + "\n")
    params = _random_scenarios(np.random.default_rng(16), csv, 24)
    assert {p.road.type for p in params} == {"sine", "bump", "iso8608", "csv", "flat"}
    assert {p.controller.algorithm for p in params} == {"passive", "conventional", "composite", "skyhook"}
    runs = run_batch(params)
    worst = 0.0
    for p, run in zip(params, runs, strict=True):
        assert run.ok and run.stopped_at == p.sim.steps
        reference = simulate(p)
        for topic, want in reference.topics.items():
            got = run.result.topics[topic]
            assert got.shape == want.shape, topic
            scale = np.maximum(np.max(np.abs(want), axis=0), 1e-300)  # per field: relative to its own size
            rel = float(np.max(np.abs(got - want) / scale))
            worst = max(worst, rel)
            assert rel <= 1e-12, f"{topic} of {p.road.type}/{p.controller.algorithm}: {rel:.3g}"
    print(f"largest relative difference from the scalar core over the batch: {worst:.3g}")
    # the batch engine's order does not matter: a scenario alone gives the same rows
    alone = simulate_batch([params[5]])[0]
    np.testing.assert_array_equal(alone.topics["/halfcar/state"], runs[5].result.topics["/halfcar/state"])


def test_a_diverging_scenario_stops_where_the_scalar_plant_stops_and_the_others_run_on() -> None:
    unstable = defaults().with_values(**{"vehicle.k_tf": 2.0e9, "sim.duration": 0.5, "controller.algorithm": "passive"})
    with pytest.raises(PlantDivergedError, match=r"in step (\d+) ->") as raised:
        simulate(unstable)
    step = int(str(raised.value).split("in step ")[1].split(" ")[0])
    fine = defaults().with_values(**{"sim.duration": 0.5})
    bad, good = run_batch([unstable, fine])
    assert bad.status == batch_kernel.DIVERGED and bad.stopped_at == step
    assert np.isnan(bad.result.topics["/halfcar/state"][step + 1 :]).all()
    assert good.ok
    np.testing.assert_array_equal(good.result.topics["/halfcar/state"], simulate(fine).topics["/halfcar/state"])
