"""Benchmark of the bag code: writing, loading against rosbags' AnyReader + deserialize, repairing.

    python -m halfcar_ros.bench.bag [--steps 5000] [--repeat 3] [--json out.json]

The bag imitates a 5 s offline run at 1 kHz: the five ``/halfcar/*`` topics and ``/clock``,
``steps + 1`` messages each (30 006 messages for 5000 steps).  Every rate is messages per second
of wall time, best of ``repeat`` runs, all measured in the same process on the same bag.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from halfcar_ros.bag.reader import load_bag
from halfcar_ros.bag.repair import repair_bag
from halfcar_ros.bag.writer import BagWriter
from halfcar_ros.topics import CLOCK_TOPIC, CLOCK_TYPE, FLOAT64_MULTI_ARRAY, LAYOUTS, encode_clock


def _write(path: Path, blobs: dict[str, list[bytes]], clock: list[bytes], stamps: list[int]) -> float:
    started = time.perf_counter()
    with BagWriter(path) as bag:
        bag.add_topic(CLOCK_TOPIC, CLOCK_TYPE)
        for name in blobs:
            bag.add_topic(name, FLOAT64_MULTI_ARRAY)
        write = bag.write
        names = list(blobs)
        for k, t in enumerate(stamps):
            write(CLOCK_TOPIC, t, clock[k])
            for name in names:
                write(name, t, blobs[name][k])
    return time.perf_counter() - started


def _rosbags_read(path: Path) -> tuple[int, float]:
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    typestore = get_typestore(Stores.ROS2_JAZZY)
    started = time.perf_counter()
    n = 0
    with AnyReader([path], default_typestore=typestore) as reader:
        for con, _t, raw in reader.messages():
            reader.deserialize(raw, con.msgtype)
            n += 1
    return n, time.perf_counter() - started


def _mcap_ros2_read(path: Path) -> tuple[int, float]:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    started = time.perf_counter()
    n = 0
    with open(next(path.glob("*.mcap")), "rb") as f:
        for _item in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            n += 1
    return n, time.perf_counter() - started


def run_benchmark(steps: int = 5000, repeat: int = 3, workdir: str | os.PathLike[str] | None = None) -> dict[str, Any]:
    """Measure and return ``{name: value}`` (rates in messages/s, times in s)."""
    rng = np.random.default_rng(0)
    n = steps + 1
    blobs = {name: layout.encode_many(rng.standard_normal((n, layout.size))) for name, layout in LAYOUTS.items()}
    clock = [encode_clock(k * 1e-3) for k in range(n)]
    stamps = [k * 1_000_000 for k in range(n)]
    messages = n * (len(blobs) + 1)
    tmp = Path(tempfile.mkdtemp(prefix="bag_bench_", dir=workdir))
    try:
        write_s = min(_write(tmp / f"w{i}", blobs, clock, stamps) for i in range(repeat))
        bag_path = tmp / "w0"
        size = sum(p.stat().st_size for p in bag_path.iterdir())
        load_s = float("inf")
        for _ in range(repeat):
            started = time.perf_counter()
            bag = load_bag(bag_path)
            load_s = min(load_s, time.perf_counter() - started)
        assert bag.message_count == messages
        rosbags_s = float("inf")
        for _ in range(repeat):
            count, seconds = _rosbags_read(bag_path)
            assert count == messages
            rosbags_s = min(rosbags_s, seconds)
        count, mcap_s = _mcap_ros2_read(bag_path)
        assert count == messages
        # repair: the bag cut in the middle of its MCAP file, metadata.yaml lost
        cut = tmp / "cut"
        shutil.copytree(bag_path, cut)
        mcap_file = next(cut.glob("*.mcap"))
        os.truncate(mcap_file, mcap_file.stat().st_size // 2)
        (cut / "metadata.yaml").unlink()
        started = time.perf_counter()
        report = repair_bag(cut)
        repair_s = time.perf_counter() - started
        return {
            "messages": messages,
            "bag_bytes": size,
            "write_msgs_per_s": messages / write_s,
            "write_s": write_s,
            "load_msgs_per_s": messages / load_s,
            "load_s": load_s,
            "rosbags_msgs_per_s": messages / rosbags_s,
            "rosbags_s": rosbags_s,
            "load_speedup_vs_rosbags": rosbags_s / load_s,
            "mcap_ros2_msgs_per_s": messages / mcap_s,
            "repair_s": repair_s,
            "repair_recovered_messages": report.messages,
            "repair_incomplete_bytes": report.files[0].incomplete_bytes,
        }
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="bench_bag", description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--json", help="also write the results to this file")
    args = parser.parse_args(argv)
    result = run_benchmark(args.steps, args.repeat)
    for key, value in result.items():
        print(f"{key:28s} {value:14.6g}" if isinstance(value, float) else f"{key:28s} {value:>14}")
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
