"""The sweep section of ``make bench``: the issue's three goals, each beside its baseline from the same run.

* batch engine: aggregate real-time factor of the compiled closed loop over 1000 scenarios x 5 s at
  1 kHz on every core (one thread per core: the kernel releases the GIL), against the scalar
  loop's (``simulate``, composite) measured just before; goal >= 5000x, i.e. the 1000 scenarios
  in <= 1 s.  Also the whole engine (road rows, packing, power) on one core, for the record;
* Dask: parallel efficiency of a sweep's tasks on a local cluster of 2 workers against the same
  tasks run one after another in this process (warm workers: each first runs one task), the median
  of alternating rounds; goal >= 80 %;
* memory: peak RSS (this process and every child: the cluster's workers) of a 10^5-scenario
  streamed sweep (the ``sweep`` command, short runs, one controller); goal < 2 GB.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from halfcar_ros.core import batch, batch_kernel
from halfcar_ros.core.params import ISO_CLASSES, Params, ParamValue, params_from_mapping
from halfcar_ros.core.simulation import simulate
from halfcar_ros.topics import CONTROLLER_STATE, STATE

CONFIG = Path(__file__).resolve().parents[2] / "config" / "halfcar.yaml"


def _scenarios(count: int, duration: float) -> list[Params]:
    rng = np.random.default_rng(16)
    out = []
    for i in range(count):
        road = ("sine", "bump", "iso8608")[i % 3]
        values: dict[str, ParamValue] = {
            "sim.duration": duration,
            "controller.algorithm": ("passive", "conventional", "composite")[(i // 3) % 3],
            "road.type": road,
            "road.iso_class": ISO_CLASSES[i % 5],
            "vehicle.M": float(rng.uniform(900.0, 1500.0)),
        }
        out.append(params_from_mapping(values, "<bench>"))
    return out


def bench_engine(count: int, duration: float, chunk: int = 50) -> dict[str, Any]:
    params = _scenarios(count, duration)
    scalar = params_from_mapping({"sim.duration": duration, "controller.algorithm": "composite"}, "<bench>")
    scalar_s = min(simulate(scalar).wall_time_s for _ in range(2))
    packed = [batch.pack(params[i : i + chunk]) for i in range(0, count, chunk)]
    n = scalar.sim.steps
    threads = os.cpu_count() or 1
    # one set of output buffers per thread, touched once (the kernel then writes into mapped memory)
    buffers = [
        (np.zeros((chunk, n + 1, STATE.size)), np.zeros((chunk, n, CONTROLLER_STATE.size)),
         np.zeros((chunk, n, 2)), np.zeros((chunk, 2), dtype=np.int64))
        for _ in range(threads)
    ]  # fmt: skip

    def kernel(i: int, t: int, m: int) -> None:
        veh, ctl, ints, x0, roads = packed[i]
        state, cs, cmd, status = buffers[t]
        batch_kernel.closed_loop(veh[:m], ctl[:m], ints[:m], x0[:m], roads[:m], state[:m], cs[:m], cmd[:m], status[:m])

    def lane(t: int) -> None:
        for i in range(t, len(packed), threads):
            kernel(i, t, len(packed[i][0]))

    kernel(0, 0, 1)  # compiled, or loaded from numba's cache
    best = float("inf")
    for _ in range(2):
        started = time.perf_counter()
        with ThreadPoolExecutor(threads) as pool:
            list(pool.map(lane, range(threads)))
        best = min(best, time.perf_counter() - started)
    started = time.perf_counter()
    for i in range(0, min(count, 200), chunk):
        batch.run_batch(params[i : i + chunk])
    whole_s = (time.perf_counter() - started) / min(count, 200)
    aggregate = count * duration / best
    return {
        "scenarios": count,
        "duration_s": duration,
        "threads": threads,
        "scalar_loop_realtime_factor": duration / scalar_s,
        "batch_kernel_wall_s": best,
        "batch_kernel_aggregate_realtime_factor": aggregate,
        "batch_vs_scalar": aggregate / (duration / scalar_s),
        "batch_whole_engine_one_core_realtime_factor": duration / whole_s,
        "goal": ">= 5000x real time in aggregate (1000 scenarios x 5 s at 1 kHz in <= 1 s)",
        "goal_met": aggregate >= 5000.0,
    }


def _grid_file(folder: Path, count: int, duration: float, controllers: str, chunk: int) -> Path:
    path = folder / f"grid_{count}.yaml"
    path.write_text(
        f"base: {CONFIG}\ncontrollers: [{controllers}]\nfixed: {{sim.duration: {duration}}}\nchunk: {chunk}\n"
        f"sample:\n  method: montecarlo\n  count: {count}\n  seed: 1\n  ranges:\n    vehicle.M: [900.0, 1500.0]\n"
        "    road.speed: [10.0, 30.0]\n    road.type: {choices: [sine, bump, iso8608]}\n"
    )
    return path


def timed_task(task: Any) -> tuple[Any, float, int]:
    """``run_task(task)``, its wall time inside the worker [s] and its minor page faults there."""
    import resource

    from halfcar_ros.sweep.results import run_task

    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    started = time.perf_counter()
    frame = run_task(task)
    seconds = time.perf_counter() - started
    return frame, seconds, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults


#: alternating rounds of the Dask figure: each round's in-process run sits next to its cluster run
DASK_ROUNDS = 3


def bench_dask(tasks: int, rounds: int = DASK_ROUNDS) -> dict[str, Any]:
    """``rounds`` times: ``tasks`` tasks in this process one after the other, then on 2 local Dask workers.

    The efficiency is the median of the rounds' ``serial / (2 parallel)``: the VM's speed drifts by
    up to 2x within minutes, and a round's two halves are seconds apart.  Besides it the figure
    splits what is lost: the tasks' own time inside the workers against the same tasks in this
    process, and Dask's share (the wall time beyond the busier worker's task time); and it counts the
    page faults per task in both places (deterministic where times are not).
    """
    from halfcar_ros.sweep.execute import dask_client
    from halfcar_ros.sweep.grid import load_grid, make_task

    with tempfile.TemporaryDirectory() as tmp:
        grid = load_grid(_grid_file(Path(tmp), tasks * 8, 5.0, "passive, conventional, composite", 8))
        work = [make_task(grid, i) for i in range(tasks)]
        timed_task(work[0])
        serial, parallel, in_workers, faults_here, faults_there = [], [], [], [], []
        with dask_client(2, None) as client:
            client.run(timed_task, work[0])  # every worker warm (numba loaded) before the clock starts
            for _ in range(rounds):
                started = time.perf_counter()
                faults_here += [timed_task(task)[2] for task in work]
                serial.append(time.perf_counter() - started)
                started = time.perf_counter()
                done = client.gather(client.map(timed_task, work, pure=False))
                parallel.append(time.perf_counter() - started)
                in_workers.append(float(sum(seconds for _, seconds, _ in done)))
                faults_there += [faults for _, _, faults in done]
    ratios = [s / (2.0 * p) for s, p in zip(serial, parallel, strict=True)]
    efficiency = float(statistics.median(ratios))
    return {
        "tasks": tasks,
        "runs": tasks * 24,
        "rounds": rounds,
        "in_process_s_by_round": serial,
        "dask_2_workers_s_by_round": parallel,
        "efficiency_by_round": ratios,
        "in_process_s": sum(serial),
        "dask_2_workers_s": sum(parallel),
        "parallel_efficiency": efficiency,
        "task_time_in_workers_s": sum(in_workers),
        "two_at_once_slowdown": sum(in_workers) / sum(serial),
        "dask_share_of_wall": 1.0 - sum(in_workers) / (2.0 * sum(parallel)),
        "page_faults_per_task_in_process": statistics.median(faults_here),
        "page_faults_per_task_in_workers": statistics.median(faults_there),
        "goal": ">= 80 % parallel efficiency on 2 local workers (median of alternating rounds)",
        "goal_met": efficiency >= 0.8,
    }


def _tree_rss(pid: int) -> int:
    import psutil

    proc = psutil.Process(pid)
    total = 0
    for p in [proc, *proc.children(recursive=True)]:
        try:
            total += p.memory_info().rss
        except psutil.Error:
            pass
    return total


def bench_memory(count: int) -> dict[str, Any]:
    with tempfile.TemporaryDirectory() as tmp:
        grid = _grid_file(Path(tmp), count, 0.02, "composite", 500)
        cmd = [sys.executable, "-m", "halfcar_ros.cli.sweep", str(grid), "--out", str(Path(tmp) / "out"), "--quiet"]
        started = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        peak = [0]

        def sample() -> None:
            while proc.poll() is None:
                try:
                    peak[0] = max(peak[0], _tree_rss(proc.pid))
                except Exception:
                    pass
                time.sleep(0.25)

        watcher = threading.Thread(target=sample, daemon=True)
        watcher.start()
        _, err = proc.communicate()
        watcher.join()
        wall = time.perf_counter() - started
        if proc.returncode != 0:
            raise RuntimeError(f"sweep of {count} scenarios failed: {err.decode()[-500:]}")
        size = (Path(tmp) / "out" / "results.parquet").stat().st_size
    return {
        "scenarios": count,
        "wall_s": wall,
        "peak_rss_mb": peak[0] / 2**20,
        "results_parquet_mb": size / 2**20,
        "goal": "a 10^5-scenario sweep streams its results and stays under 2 GB RSS (sweep process and workers)",
        "goal_met": count >= 100_000 and peak[0] < 2 * 2**30,
    }


def run_benchmark(quick: bool = False) -> dict[str, Any]:
    """The three figures (``quick``: smaller sizes, a smoke test)."""
    return {
        "batch_engine": bench_engine(200 if quick else 1000, 5.0),
        "dask": bench_dask(8 if quick else 40),
        "memory": bench_memory(10_000 if quick else 100_000),
    }
