"""The parameter descriptors the nodes declare: units, ranges, read-only."""

from __future__ import annotations

from pathlib import Path

from halfcar_ros.core.params import SCHEMA, SPECS
from halfcar_ros.nodes.parameters import descriptor_for

CONFIG = str(Path(__file__).resolve().parents[2] / "config" / "halfcar.yaml")


def test_descriptors_carry_units_ranges_and_read_only() -> None:
    mass = descriptor_for(SPECS["vehicle.M"])
    assert "[kg]" in mass.description and mass.read_only
    assert mass.floating_point_range[0].from_value == 0.0
    substeps = descriptor_for(SPECS["sim.substeps"])
    assert (substeps.integer_range[0].from_value, substeps.integer_range[0].to_value) == (1, 1000)
    road = descriptor_for(SPECS["road.type"])
    assert "sine" in road.additional_constraints
    assert all(descriptor_for(spec).description for spec in SCHEMA)
    # a live parameter is writable only where its node declares it so, and then its range is the core check's
    gain = SPECS["controller.k_1"]
    assert descriptor_for(gain).read_only and descriptor_for(gain).floating_point_range
    live = descriptor_for(gain, writable=True)
    assert not live.read_only and not live.floating_point_range and "realtime" in live.description
