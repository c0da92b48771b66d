"""The link options' values (one-line errors naming the option) and the fault times of a schedule."""

from __future__ import annotations

import pytest

from halfcar_ros.cli.common import UsageError
from halfcar_ros.graph.link_schedule import LinkFaultPlan, parse_link_faults, parse_partition


def test_good_values_are_parsed() -> None:
    plan = parse_link_faults("2.5", "3:5", "2mbit")
    assert plan == LinkFaultPlan(2.5, (3.0, 5.0), "2mbit", 2_000_000)
    assert plan.given() == ["--link-loss", "--link-partition", "--link-rate"]
    assert parse_link_faults(None, None, None).given() == []
    assert parse_partition("0:0.5") == (0.0, 0.5)


@pytest.mark.parametrize(
    ("loss", "partition", "rate", "expected"),
    [
        ("-1", None, None, "--link-loss -1: allowed: a percentage 0..100 (e.g. 5)"),
        ("nan", None, None, "--link-loss nan: allowed: a percentage 0..100 (e.g. 5)"),
        ("five", None, None, "--link-loss five: allowed: a percentage 0..100 (e.g. 5)"),
        (None, "3", None, "--link-partition 3: allowed: T0:T1, seconds after the plant started with 0 <= T0 < T1"),
        (None, "5:5", None, "--link-partition 5:5: allowed: T0:T1"),
        (None, "-1:2", None, "--link-partition -1:2: allowed: T0:T1"),
        (None, "1:inf", None, "--link-partition 1:inf: allowed: T0:T1"),
        (None, None, "fast", "--link-rate fast: allowed: a number and a tc unit"),
        (None, None, "10bit", "--link-rate 10bit: allowed: a number and a tc unit"),
    ],
)
def test_bad_values_name_the_option_and_what_is_allowed(
    loss: str | None, partition: str | None, rate: str | None, expected: str
) -> None:
    with pytest.raises(UsageError) as info:
        parse_link_faults(loss, partition, rate)
    assert str(info.value).startswith(expected), str(info.value)
    assert "\n" not in str(info.value)
