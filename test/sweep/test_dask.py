"""``sweep`` on real Dask: a ``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1, started
and stopped here; the rows equal the in-process run's row for row, also when a worker is killed
mid-sweep (Dask reschedules its tasks), and on the default local cluster."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pandas as pd
import pytest

from halfcar_ros.cli.sweep import run

from .conftest import CONFIG, ROOT

BIN = Path(sys.executable).parent


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    env["DASK_DISTRIBUTED__WORKER__DAEMON"] = "False"
    return env


@pytest.fixture
def cluster(tmp_path: Path) -> Iterator[tuple[str, list[subprocess.Popen[bytes]]]]:
    """A scheduler and two single-threaded workers without nannies (a killed worker stays dead)."""
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs: list[subprocess.Popen[bytes]] = []
    logs = []
    try:
        log = (tmp_path / "scheduler.log").open("wb")
        logs.append(log)
        procs.append(subprocess.Popen(
            [str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
            stdout=log, stderr=subprocess.STDOUT, env=_env(),
        ))  # fmt: skip
        for name in ("w1", "w2"):
            log = (tmp_path / f"{name}.log").open("wb")
            logs.append(log)
            procs.append(subprocess.Popen(
                [str(BIN / "dask"), "worker", address, "--name", name, "--nthreads", "1", "--no-nanny",
                 "--host", "127.0.0.1", "--no-dashboard"],
                stdout=log, stderr=subprocess.STDOUT, env=_env(),
            ))  # fmt: skip
        from distributed import Client

        with Client(address, timeout="60s") as client:
            client.wait_for_workers(2, timeout=60)
        yield address, procs
    finally:
        for proc in reversed(procs):
            if proc.poll() is None:
                proc.terminate()
        for proc in procs:
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        for log in logs:
            log.close()


def _grid(tmp_path: Path, chunks: int) -> Path:
    path = tmp_path / f"grid{chunks}.yaml"
    path.write_text(
        f"base: {CONFIG}\ncontrollers: [passive, conventional, composite]\nfixed: {{sim.duration: 1.5}}\nchunk: 1\n"
        f"sample:\n  method: lhs\n  count: {chunks}\n  seed: 5\n  ranges:\n    vehicle.M: [900.0, 1500.0]\n"
        "    road.iso_class: {choices: [A, B, C, D, E]}\n    road.type: {choices: [iso8608, bump, sine]}\n"
    )
    return path


def _reference(grid: Path, out: Path) -> pd.DataFrame:
    assert run([str(grid), "--out", str(out), "--workers", "0", "--quiet"]) == 0
    return pd.read_parquet(out / "results.parquet")


def test_a_real_cluster_gives_the_in_process_rows_even_when_a_worker_is_killed_mid_sweep(
    tmp_path: Path, cluster: tuple[str, list[subprocess.Popen[bytes]]]
) -> None:
    address, procs = cluster
    grid = _grid(tmp_path, 30)
    reference = _reference(grid, tmp_path / "in_process")
    # worker w1 killed (SIGKILL) once the first tasks are in; w2 does the rest, with what w1 held
    out = tmp_path / "killed"
    sweep = subprocess.Popen(
        [sys.executable, "-m", "halfcar_ros.cli.sweep", str(grid), "--out", str(out), "--scheduler", address],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=_env(), cwd=ROOT,
    )  # fmt: skip
    deadline = time.monotonic() + 120
    parts = out / "parts"
    while time.monotonic() < deadline and sweep.poll() is None:
        done = len(list(parts.glob("chunk-*.parquet"))) if parts.is_dir() else 0
        if done >= 1:
            break
        time.sleep(0.005)
    done_at_kill = len(list(parts.glob("chunk-*.parquet")))
    print(f"killed w1 with {done_at_kill} of 30 tasks done")
    os.kill(procs[1].pid, signal.SIGKILL)
    _, stderr = sweep.communicate(timeout=180)
    assert sweep.returncode == 0, stderr.decode()
    assert 1 <= done_at_kill < 30, "the worker was not killed mid-sweep"
    assert procs[1].wait(timeout=10) == -signal.SIGKILL
    pd.testing.assert_frame_equal(pd.read_parquet(out / "results.parquet"), reference, check_exact=True)
    assert b"ETA" in stderr  # the progress bar ran


def test_the_default_local_cluster_gives_the_in_process_rows(tmp_path: Path) -> None:
    grid = _grid(tmp_path, 6)
    reference = _reference(grid, tmp_path / "in_process")
    assert run([str(grid), "--out", str(tmp_path / "local"), "--workers", "2", "--quiet"]) == 0
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "local" / "results.parquet"), reference, check_exact=True)
