"""The bench's figures reach doc/performance.md and the README from one run, with their commit."""

from __future__ import annotations

from pathlib import Path

from halfcar_ros.bench import figures_block

ROOT = Path(__file__).resolve().parents[2]

RESULTS = {
    "machine": {"date_utc": "2026-12-16 20:00", "cpus": 2, "platform": "Linux", "python": "3.11.7",
                "load_before": 0.5, "load_after": 1.5},
    "sections": {
        "offline": {"bare_plant_realtime_factor": 120.0, "goal_met": True,
                    "controllers": {"composite": {"realtime_factor": 55.0}}},
        "graph": {
            "lockstep": {"duration_s": 5.0, "separate": {"ratio_median": 1.25, "cpu_us_per_step_median": 390.0,
                         "ping_pong_cpu_us_per_round_trip_median": 250.0, "cpu_over_ping_pong_cpu": 1.56,
                         "cpu_us_per_step_by_process": {"plant": 120.0},
                         "runs": [{"ratio": 1.25, "ping_pong_us": 300.0, "step_time_us": 375.0}]}},
            "realtime": {"duration_s": 30.0, "separate_alone": {"cores": 0.55, "period_error_p99_ms": 0.1,
                         "deadline_miss_fraction_by_run": [0.0005], "cores_by_run": [0.55],
                         "fallback_steps_by_run": [3], "recording_complete_by_run": [True]},
                         "stall_probed": {"runs": [
                             {"deadline_miss_fraction": 0.004, "deadline_miss_fraction_outside_machine_stalls": 0.0002,
                              "machine_stalls_seen": 405, "machine_stall_max_ms": 11.7},
                             {"deadline_miss_fraction": 0.012, "deadline_miss_fraction_outside_machine_stalls": 0.0008,
                              "machine_stalls_seen": 658, "machine_stall_max_ms": 31.9}]}},
            "goals": {"lockstep_over_ping_pong[separate]": {"met": True},
                      "lockstep_cpu_us_per_step[separate]": {"met": True},
                      "realtime_cores[separate,alone]": {"met": True},
                      "realtime_fallback_fraction[separate,alone]": {"met": False}},
        },
        "bag": {"load_speedup_vs_rosbags": 19.0},
        "sweep": {"dask": {"parallel_efficiency": 0.72, "efficiency_by_round": [0.70, 0.72, 0.81],
                           "in_process_s_by_round": [2.1, 2.2, 2.09], "two_at_once_slowdown": 1.33,
                           "page_faults_per_task_in_workers": 1172.0, "page_faults_per_task_in_process": 672.0,
                           "dask_share_of_wall": 0.043, "goal_met": False}},
        "recorder": {"live": {"max_lossless_msgs_per_s": 48817.3, "all_lossless": True},
                     "offline_bag_writer": {"msgs_per_s": 870140.0}, "max_lossless_over_realtime_demand": 8.14},
        "two_hosts": {"lockstep": {"duration_s": 5.0, "ratio_by_run": [1.8, 1.59], "ping_pong_us_by_run": [157, 168],
                                   "step_time_us_by_run": [282.6, 267.1],
                                   "step_over_two_host_ping_pong": 1.59, "goal_met": False},
                      "lockstep_composed": {"duration_s": 5.0, "ratio_by_run": [1.2, 1.1],
                                            "ping_pong_us_by_run": [157, 168],
                                            "step_time_us_by_run": [188.4, 184.8],
                                            "step_over_two_host_ping_pong": 1.15, "goal_met": True},
                      "realtime": {"duration_s": 10.0, "command_timeout_ms": 5.0, "command_age_p50_ms": 1.0,
                                   "command_age_p99_ms": 1.0, "command_age_max_ms": 7.0, "fallback_steps": 8,
                                   "ticks": 10001.0}},
    },
}  # fmt: skip


def test_the_block_carries_the_commit_every_figure_its_baseline_and_its_goal() -> None:
    text = figures_block.block(RESULTS, "abc1234")
    assert text.startswith("`make bench` at commit abc1234, 2026-12-16 20:00 UTC")
    assert "| offline closed loop, composite, 1 kHz | 55.0x real time | bare plant RK4 step 120x" in text
    assert "1.25x the ping-pong (runs: 1.25; steps 375 us)" in text and "<= 1.3x: **met**" in text
    assert "390 us (plant 120; 1.56x the ping-pong's)" in text and "<= 400 us: **met**" in text
    assert "0.55 cores" in text and "cores <= 0.6: **met**" in text
    assert "passive steps [3]; bags complete 1 of 1" in text and "passive <= 0.5 %: not met" in text
    assert "| 19.0x rosbags |" in text and ">= 10x: **met**" in text
    assert "48817 msgs/s (8.1x what the realtime graph needs) | `BagWriter` alone 870140 msgs/s" in text
    assert "misses 0.40, 1.20 %; outside the machine's stalls 0.020, 0.080 %" in text
    assert "405 (max 11.7 ms), 658 (max 31.9 ms) | outside stalls <= 0.1 %: **met**" in text
    assert (
        "| two hosts, lockstep step, separate processes (2 runs of 5 s) | 1.59x the two-host ping-pong (runs: "
        "1.80, 1.59; steps 283, 267 us) | two-host ping-pong before each run: 157, 168 us | <= 1.5x: not met |" in text
    )
    assert (
        "| two hosts, lockstep step, the rig composed (2 runs of 5 s) | 1.15x the two-host ping-pong (runs: "
        "1.20, 1.10; steps 188, 185 us) | two-host ping-pong before each run: 157, 168 us | <= 1.5x: **met** |" in text
    )
    assert "command age p50 / p99 / max 1 / 1 / 7 ms; passive steps 8 of 10001" in text
    assert (
        "72 % parallel efficiency (median of 3 alternating rounds: 70, 72, 81 %; the tasks ran 1.33x as long "
        "in the workers, with 1172 page faults per task against 672; Dask's own share of the wall time 4 %) "
        "| in-process batch by round: 2.1, 2.2, 2.1 s | >= 80 %: not met" in text
    )
    line = figures_block.readme_line(RESULTS, "abc1234")
    assert "at abc1234" in line and "1.25x" in line and "0.55 cores" in line


def test_the_figures_replace_only_what_stands_between_the_markers(tmp_path: Path) -> None:
    page = tmp_path / "page.md"
    page.write_text(f"# Title\n\nbefore\n{figures_block.BEGIN}\nold\n{figures_block.END}\nafter\n")
    assert figures_block.replace_between(page, figures_block.BEGIN, figures_block.END, "new figures")
    assert page.read_text() == f"# Title\n\nbefore\n{figures_block.BEGIN}\nnew figures\n{figures_block.END}\nafter\n"
    assert not figures_block.replace_between(tmp_path / "none.md", figures_block.BEGIN, figures_block.END, "x")


def test_the_pages_have_their_markers_once() -> None:
    for path, (begin, end) in (
        (ROOT / "doc" / "performance.md", (figures_block.BEGIN, figures_block.END)),
        (ROOT / "README.md", (figures_block.README_BEGIN, figures_block.README_END)),
    ):
        text = path.read_text(encoding="utf-8")
        assert text.count(begin) == 1 and text.count(end) == 1 and text.index(begin) < text.index(end), path


def test_failed_runs_are_named_beside_their_figures() -> None:
    graph = {
        "lockstep": {"duration_s": 5.0, "separate": {"ratio_median": 1.25, "failures": ["lockstep timeout: no command"],
                     "runs": [{"ratio": 1.25, "ping_pong_us": 300.0, "step_time_us": 375.0},
                              {"ratio": None, "ping_pong_us": 310.0, "step_time_us": None}]}},
        "realtime": {"duration_s": 30.0, "separate_alone": {
            "cores": 1.7, "deadline_miss_fraction_by_run": [0.02, None], "cores_by_run": [1.7, None],
            "recording_complete_by_run": [True, False], "failures": ["the plant finished but power_monitor | x"]}},
        "goals": {"lockstep_over_ping_pong[separate]": {"met": False}},
    }  # fmt: skip
    text = "\n".join(figures_block.graph_rows(graph))
    assert "steps 375, n/a us; **1 of 2 runs failed** (lockstep timeout: no command))" in text
    assert "misses 2.000, n/a %" in text
    assert "bags complete 1 of 2; **1 of 2 runs failed** (the plant finished but power_monitor / x)" in text
