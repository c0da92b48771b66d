"""The recorder's check of the every-step topics: which steps are missing, from the messages' own k."""

from __future__ import annotations

import numpy as np

from halfcar_ros.bag.continuity import StepContinuity
from halfcar_ros.topics import COMMAND, STATE


def _state(k: int) -> bytes:
    row = np.zeros(STATE.size)
    row[0], row[1] = k * 0.001, k
    return STATE.encode(row)


def test_gaps_in_k_are_the_missing_steps_with_the_time_after_them() -> None:
    check = StepContinuity()
    for k in (0, 1, 2, 5, 6, 9):
        check.see(STATE.name, _state(k))
    report = check.report()[STATE.name]
    assert report["missing"] == 4
    assert [(g["first"], g["last"], g["count"]) for g in report["gaps"]] == [(3, 4, 2), (7, 8, 2)]
    assert report["gaps"][0]["t_after"] == 0.005


def test_a_complete_topic_is_not_reported_and_other_topics_are_not_looked_at() -> None:
    check = StepContinuity()
    for k in range(10):
        check.see(STATE.name, _state(k))
    check.see(COMMAND.name, COMMAND.encode(np.array([0.0, 7.0, 1.0, 2.0])))  # commands may skip steps
    check.see(STATE.name, b"\x00\x01\x00\x00")  # another shape: not looked at
    assert check.report() == {}
    check.see(STATE.name, _state(3))  # a step again
    assert check.report()[STATE.name]["out_of_order"] == 1
