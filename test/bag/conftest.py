"""Shared fixtures of the bag tests: a reference data set written with BagWriter, a corrupt copy, shuffled times."""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from halfcar_ros.bag.writer import BagWriter
from halfcar_ros.topics import CLOCK_TOPIC, CLOCK_TYPE, FLOAT64_MULTI_ARRAY, LAYOUTS, STATE, encode_clock

#: Floats whose exact bits must survive: signed zeros, extremes, subnormals, inf, NaN.
SPECIAL = np.array(
    [0.0, -0.0, 1e-310, -5e-324, np.finfo(float).max, -np.finfo(float).tiny, np.inf, -np.inf, np.nan, 1 / 3]
)


@dataclass
class Reference:
    path: Path
    rows: dict[str, np.ndarray]  # topic -> (n, size)
    stamps: dict[str, np.ndarray]  # topic -> log times [ns]
    clock_t: np.ndarray
    order: list[tuple[str, int]]  # (topic, index) in write order
    custom_data: dict[str, str]


def make_rows(n: int, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    rows = {}
    for name, layout in LAYOUTS.items():
        r = rng.standard_normal((n, layout.size)) * 10.0 ** rng.integers(-8, 8, (n, layout.size))
        r[:, 0] = np.arange(n) * 1e-3
        r[:, 1] = np.arange(n)
        flat = r[:, 2:].reshape(-1)
        flat[: SPECIAL.size] = SPECIAL
        rows[name] = r
    return rows


def write_reference(path: Path, n: int = 300, seed: int = 0, **writer_kw: object) -> Reference:
    rows = make_rows(n, seed)
    custom = {
        "halfcar_ros.params": "/**:\n  ros__parameters:\n    vehicle:\n      M: 1100.0\n",
        "halfcar_ros.controller": "composite",
        "note": "unicode ✓, quotes ' \" and: colons",
    }
    order: list[tuple[str, int]] = []
    stamps = {name: np.arange(n, dtype=np.int64) * 1_000_000 + 17 for name in rows}
    clock_t = np.arange(n) * 1e-3 + 1234.5
    with BagWriter(path, custom_data=custom, **writer_kw) as bag:  # type: ignore[arg-type]
        bag.add_topic(CLOCK_TOPIC, CLOCK_TYPE)
        for name in rows:
            bag.add_topic(name, FLOAT64_MULTI_ARRAY)
        blobs = {name: LAYOUTS[name].encode_many(rows[name]) for name in rows}
        for k in range(n):
            bag.write(CLOCK_TOPIC, int(stamps["/halfcar/state"][k]), encode_clock(float(clock_t[k])))
            order.append((CLOCK_TOPIC, k))
            for name in rows:
                bag.write(name, int(stamps[name][k]), blobs[name][k])
                order.append((name, k))
    stamps[CLOCK_TOPIC] = stamps["/halfcar/state"].copy()
    return Reference(path, rows, stamps, clock_t, order, custom)


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Reference:
    return write_reference(tmp_path_factory.mktemp("bag") / "ref", chunk_size=8192)


def bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


@pytest.fixture
def make_reference():
    """``make_reference(path, n=..., **BagWriter options) -> Reference``."""
    return write_reference


def _corrupt_copy(bag: Path, dest: Path) -> Path:
    """A copy of the one-file bag ``bag`` at ``dest`` with one flipped byte inside a chunk's message data."""
    shutil.copytree(bag, dest)
    (mcap,) = dest.glob("*.mcap")
    data = bytearray(mcap.read_bytes())
    data[len(data) // 3] ^= 0xFF
    mcap.write_bytes(bytes(data))
    return dest


@pytest.fixture
def corrupt_copy():
    """``corrupt_copy(bag, dest) -> dest``: a copy of a bag with one flipped byte inside a chunk."""
    return _corrupt_copy


@pytest.fixture
def shuffled_bag(tmp_path: Path) -> tuple[Path, np.ndarray, np.ndarray]:
    """(path, receive times, rows) of 400 /halfcar/state messages received in shuffled order (overlapping chunks)."""
    stamps = np.random.default_rng(9).permutation(400) * 1000 + 5
    rows = np.random.default_rng(400).standard_normal((400, STATE.size))
    rows[:, 1] = np.arange(400)
    with BagWriter(tmp_path / "b", chunk_size=3000) as bag:
        bag.add_topic(STATE.name, FLOAT64_MULTI_ARRAY)
        for t, blob in zip(stamps, STATE.encode_many(rows), strict=True):
            bag.write(STATE.name, int(t), blob)
    return tmp_path / "b", stamps, rows
