"""The soak, short: 20 s of the realtime graph at 250 Hz, recorded, beside two CPU hogs; no message lost, memory flat.

The long version is ``python scripts/soak.py --minutes 10 --hogs 2`` (1 kHz; goals: none lost, < 10 %
memory growth after the first minute).  Here the graph steps at 250 Hz so that it fits the machine
it is tested on: on a VM slowed to a fifth of its speed the 1 kHz graph needed 1.96 cores of 2 beside
the hogs and the probes while the host held each vCPU off for 2.2 s of the 20, its recorder
received the states up to 42 s late, and the run ended with 17751 states not yet delivered.  The
guarantee tested is that nothing is lost while the graph fits beside other work; what it costs at
1 kHz is ``make bench``'s and the long soak's.  Memory growth is counted from 5 s after the plant's
first step (on a slow, loaded VM the nodes were still at half their size 5 s after every process was
up) and bounded by 10 % of the process size or 20 MB, whichever is larger: the writers' histories
(DYNAMIC_REUSABLE, depth 30000) fill a sample at a time through the whole run, about 0.6 kB per
sample, so the controller's two writers alone grow about 0.3 MB/s, 4-5 MB over the 15 s window; a
leak of a few kB per step -- e.g. a list growing every tick -- adds 15 MB or more.  The hogs (one
busy loop per core, normal priority) run where the rig's processes can take SCHED_FIFO above them,
the design's condition for losing nothing beside other work.  Deadline misses are reported, not
asserted (they measure the loaded machine).  Domain 118.
"""

from __future__ import annotations

import json
from pathlib import Path

from halfcar_ros.bench.soak import NODE_NAMES, run
from halfcar_ros.nodes.scheduling import fifo_permitted

RATE_HZ = 250  # sim.rate_hz of the short soak (see the module docstring)


def test_soak_20s_beside_two_hogs_no_message_lost_memory_flat(tmp_path: Path) -> None:
    out = tmp_path / "soak"
    hogs = 2 if fifo_permitted() else 0
    code = run(
        [
            "--seconds", "20", "--warmup", "5", "--sample-period", "1", "--out", str(out), "--domain-id", "118",
            "--max-growth-pct", "10", "--max-growth-mb", "20", "--quiet", "--stall-probe", "--hogs", str(hogs),
            "-p", f"sim.rate_hz:={RATE_HZ}.0", "-p", "sim.command_timeout:=0.02",
        ]
    )  # fmt: skip
    report = json.loads((out / "soak.json").read_text())
    assert report["hogs"] == hogs
    assert (out / "soak.md").is_file() and (out / "soak.png").stat().st_size > 10_000
    assert report["run_graph_exit_code"] == 0, report["run"]
    topics = {row["topic"] for row in report["messages"]}
    assert {"/halfcar/state", "/halfcar/command", "/halfcar/road", "/halfcar/power"} <= topics
    for row in report["messages"]:
        assert row["published"] > 0 and row["lost"] == 0, row
    recording = report["run"]["recording"]  # run_graph's own check agrees
    assert recording["complete"] and recording["missing"] == 0, recording
    state = next(row for row in report["messages"] if row["topic"] == "/halfcar/state")
    assert state["published"] == 20 * RATE_HZ + 1
    loop_at = report["plant_loop_from_s"]  # the plant's first step, on the sampler's clock
    assert 0.0 < report["all_nodes_up_at_s"] and 0.0 < loop_at < report["wall_time_s"] - 20.0
    assert report["memory_baseline_from_s"] >= loop_at + 5.0
    for name in NODE_NAMES:
        entry = report["memory"][name]
        assert entry["samples"] >= 5, (name, entry)
        assert entry["ok"], (name, entry)
    stalls = report["machine_stalls"]  # --stall-probe: the misses set against the machine's stalls
    assert (
        stalls["plant_summary"] is True and stalls["misses"] == report["timing"]["plant_simulator"]["deadline_misses"]
    )
    deadlines = next(v for v in report["verdicts"] if "deadlines:" in v)
    if all(p["scheduling"].startswith("SCHED_FIFO") for p in stalls["probes"]):
        assert stalls["misses_in_machine_stalls"] is not None
        assert "during machine stalls" in deadlines and "outside them (stall probe)" in deadlines
    else:  # no SCHED_FIFO here: the probes' gaps are not the machine's, nothing is attributed
        assert stalls["misses_in_machine_stalls"] is None and "stall probe" not in deadlines
    assert code == 0, report["verdicts"]
    print("\n" + "\n".join(report["verdicts"]))


def test_soak_arithmetic_on_a_known_series() -> None:
    """The report's numbers on hand-made data: growth window, published counts, losses."""
    from halfcar_ros.bench.soak_memory import ProcTrack, Sample, growth
    from halfcar_ros.bench.soak_report import compare, published_per_topic

    track = ProcTrack(1, "plant_simulator", [Sample(t, kb) for t, kb in ((1, 1000), (6, 2000), (10, 2100), (20, 9000))])
    g = growth(track, warmup_s=5.0, end_s=15.0)  # the sample at 20 s (shutdown) is outside the window
    assert g["samples"] == 2 and g["growth_mb"] == round(100 / 1024, 2) and g["growth_pct"] == 5.0
    nodes = {
        "plant_simulator": {"published": {"/halfcar/state": 11}},
        "controller": {"msgs_out": 20},  # no per-topic counts (an older summary): half each
        "road_profile": {"published": {"/halfcar/road": 11}},
        "power_monitor": {"published": {"/halfcar/power": 11}},
    }
    published = published_per_topic(nodes)
    assert published == {
        "/halfcar/state": 11, "/halfcar/command": 10, "/halfcar/controller_state": 10,
        "/halfcar/road": 11, "/halfcar/power": 11,
    }  # fmt: skip
    rows = {r["topic"]: r for r in compare(published, {"/halfcar/state": 11, "/halfcar/command": 9})}
    assert rows["/halfcar/state"]["lost"] == 0 and rows["/halfcar/command"]["lost"] == 1
    assert rows["/halfcar/power"]["lost"] == 11
