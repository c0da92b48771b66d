"""The soak's memory sampler names each process by the executable it runs, even one first seen before its exec."""

from __future__ import annotations

import os
import time

from halfcar_ros.bench.soak_memory import MemorySampler


def test_a_process_sampled_between_its_fork_and_its_exec_is_named_once_it_has_execed() -> None:
    go_r, go_w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: still this process's command line until told, then a node's
        try:
            os.close(go_w)
            os.read(go_r, 1)
            os.execv("/bin/sleep", ["/opt/ws/install/halfcar_ros/lib/halfcar_ros/recorder", "30"])
        finally:
            os._exit(1)
    os.close(go_r)
    try:
        sampler = MemorySampler(os.getpid(), ("recorder",))
        assert not sampler.sample(0.0)  # before the exec: the child looks like its parent
        assert sampler.tracks[pid].name != "recorder"
        os.close(go_w)  # now exec
        deadline = time.monotonic() + 60.0
        while not sampler.sample(time.monotonic()) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert sampler.tracks[pid].name == "recorder"
        assert sampler.all_up_at is not None and len(sampler.tracks[pid].samples) >= 2
    finally:
        os.kill(pid, 9)
        os.waitpid(pid, 0)
