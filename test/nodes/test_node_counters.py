"""What a node reports at shutdown: rejections by reason, and CPU time from the first message on."""

from __future__ import annotations

import time

from halfcar_ros.nodes.node_counters import Counters, Usage


def test_rejections_are_counted_by_reason_and_in_total() -> None:
    counters = Counters()
    for reason in ("non_finite", "layout", "non_finite"):
        counters.reject(reason)
    assert counters.rejected == {"non_finite": 2, "layout": 1} and counters.rejected_total == 3


def test_cpu_time_running_leaves_out_what_came_before_the_first_message() -> None:
    usage = Usage()
    deadline = time.process_time() + 0.05
    while time.process_time() < deadline:  # start-up work
        pass
    usage.cpu_first_message = time.process_time()
    deadline = usage.cpu_first_message + 0.05
    while time.process_time() < deadline:  # the run
        pass
    usage.end()
    report = usage.report()
    assert report == usage.report()  # frozen at the end
    assert report["cpu_time_s"] >= 0.1 and 0.05 <= report["cpu_time_running_s"] < report["cpu_time_s"]
    assert report["wall_time_s"] >= report["cpu_time_running_s"]
