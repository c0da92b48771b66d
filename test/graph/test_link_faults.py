"""The link faults' rule texts and input checks (halfcar_ros/graph/link_faults.py); the rules at
work, in real namespaces, are in test_netns.py."""

from __future__ import annotations

import pytest

from halfcar_ros.graph.link_faults import LinkInputError, check_loss, faults_script, parse_rate, tbf_args


@pytest.mark.parametrize(
    ("text", "bps"),
    [("2mbit", 2_000_000), ("1.5mbit", 1_500_000), ("500kbit", 500_000), ("1mbps", 8_000_000),
     ("64kbps", 512_000), ("1mibit", 1_048_576), ("1kbit", 1_000), ("100gbit", 100_000_000_000), ("2MBit", 2_000_000)],
)  # fmt: skip
def test_rates_are_read_in_tc_units(text: str, bps: int) -> None:
    assert parse_rate(text) == bps


@pytest.mark.parametrize("text", ["2", "", "2 mbit", "mbit", "2mbits", "999bit", "101gbit", "-2mbit", "1e3kbit"])
def test_a_rate_outside_what_is_allowed_is_one_line_naming_it(text: str) -> None:
    with pytest.raises(LinkInputError) as info:
        parse_rate(text)
    assert str(info.value).startswith(f"link rate {text!r}: allowed:") and "\n" not in str(info.value)


@pytest.mark.parametrize("pct", [0, 0.01, 5, "2.5", 100])
def test_loss_in_range_is_taken(pct: object) -> None:
    assert check_loss(pct) == float(pct)  # type: ignore[arg-type]


@pytest.mark.parametrize("pct", [-0.1, 100.01, float("nan"), float("inf"), "x", None])
def test_loss_out_of_range_is_one_line_naming_it(pct: object) -> None:
    with pytest.raises(LinkInputError, match=r"^link loss .*: allowed: a percentage 0\.\.100"):
        check_loss(pct)  # type: ignore[arg-type]


def test_the_faults_chain_holds_the_partition_first_and_the_loss_in_hundredths_of_a_percent() -> None:
    assert faults_script(0.0, False).splitlines() == ["flush chain inet halfcar_link faults"]
    lines = faults_script(2.5, True).splitlines()
    assert lines[1] == "add rule inet halfcar_link faults counter name partition_drop drop"
    assert lines[2].endswith("meta l4proto udp numgen random mod 10000 < 250 counter name loss_drop drop")


def test_tbf_gets_the_rate_in_bits_a_burst_of_at_least_four_frames_and_a_100_ms_queue() -> None:
    assert tbf_args("hc-rig", 1_000_000)[-6:] == ["rate", "1000000bit", "burst", "6056", "latency", "100ms"]
    assert tbf_args("hc-rig", 1_000_000_000)[-4:-2] == ["burst", "1250000"]  # 10 ms at the rate
