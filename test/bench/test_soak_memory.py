"""The soak's memory sampler names each process by the executable it runs, even one first seen before its exec."""

from __future__ import annotations

import os
import time

from halfcar_ros.bench.soak_memory import MemorySampler


def test_a_process_sampled_between_its_fork_and_its_exec_is_named_once_it_has_execed() -> None:
    pid = os.fork()
    if pid == 0:  # the child: still this process's command line for 2 s, then a node's
        try:
            time.sleep(2.0)
            os.execv("/bin/sleep", ["/opt/ws/install/halfcar_ros/lib/halfcar_ros/recorder", "3"])
        finally:
            os._exit(1)
    try:
        sampler = MemorySampler(os.getpid(), ("recorder",))
        assert not sampler.sample(0.0)  # before the exec: the child looks like its parent
        assert sampler.tracks[pid].name != "recorder"
        deadline = time.monotonic() + 10.0
        while not sampler.sample(time.monotonic()) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert sampler.tracks[pid].name == "recorder"
        assert sampler.all_up_at is not None and len(sampler.tracks[pid].samples) >= 2
    finally:
        os.kill(pid, 9)
        os.waitpid(pid, 0)
