"""RoadProfile's step rows: the ROAD layout, right and left limits at the jumps, the cached row() equal to rows()."""

from __future__ import annotations

import math

import numpy as np
import pytest

from halfcar_ros.core.params import Params, defaults
from halfcar_ros.core.roads import make_road
from halfcar_ros.topics import ROAD


def params(**values: object) -> Params:
    return defaults().with_values(**values)  # type: ignore[arg-type]


def test_rows_layout_and_continuity() -> None:
    dt = 1e-3
    for p in (params(), params(**{"road.type": "bump"}), params(**{"road.type": "iso8608"})):
        road = make_road(p)
        rows = road.rows(3000, dt)
        assert rows.shape == (3000, ROAD.size)
        k = np.arange(3000)
        np.testing.assert_array_equal(rows[:, 0], k * dt)
        np.testing.assert_array_equal(rows[:, 1], k)
        np.testing.assert_allclose(rows[:, 2:6], road.sample(k * dt).T, rtol=0, atol=1e-12)
        np.testing.assert_allclose(rows[:-1, 6:8], rows[1:, 2:4], rtol=0, atol=1e-16)  # heights continuous
        np.testing.assert_allclose(rows[:, 6:10], road.sample((k + 1) * dt, left=True).T, rtol=0, atol=1e-12)
        seq = [road.row(kk, dt) for kk in (0, 1, 2047, 2048, 2999, 123)]  # row() (cached chunks) == rows()
        np.testing.assert_allclose(seq, rows[[0, 1, 2047, 2048, 2999, 123]], rtol=0, atol=1e-12)
        fresh = make_road(p)
        np.testing.assert_array_equal(
            [fresh.row(kk, dt) for kk in (2999, 2048, 0, 123, 2047, 1)], np.array(seq)[[4, 3, 0, 5, 2, 1]]
        )
    # the sine's rear kink at tau = 165 steps: row 164 ends with the left limit (rate 0), row 165 starts with 2 pi f A
    rows = make_road(params()).rows(200, dt)
    assert rows[164, ROAD.index("z_rr_dot_end")] == 0.0
    assert rows[165, ROAD.index("z_rr_dot")] == pytest.approx(0.03 * 10 * math.pi)
