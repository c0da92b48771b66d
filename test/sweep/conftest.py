"""Small grid files for the sweep tests (short runs, few scenarios: seconds each)."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config" / "halfcar.yaml"

SMALL_GRID = f"""\
base: {CONFIG}
controllers: [passive, conventional, composite]
fixed: {{sim.duration: 0.6}}
chunk: 2
axes:
  vehicle.M: [900.0, 1450.0]
  controller.gamma_1@conventional: [1.0e-5, 1.0e-3]
  road:
    - {{road.type: iso8608, road.iso_class: C}}
    - {{road.type: bump, road.bump_start: 0.1}}
sample:
  method: sobol
  count: 2
  seed: 3
  ranges:
    vehicle.I: [450.0, 750.0]
    road.iso_seed: [1, 50]
"""


@pytest.fixture
def small_grid(tmp_path: Path) -> Path:
    path = tmp_path / "grid.yaml"
    path.write_text(SMALL_GRID)
    return path
