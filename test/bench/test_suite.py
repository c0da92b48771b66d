"""``make bench``'s runner: the chosen sections' results, table and picture; the pages only after a whole run."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_a_quick_run_of_some_sections_writes_its_results_and_picture_and_leaves_the_pages(tmp_path: Path) -> None:
    pages = {path: path.read_bytes() for path in (ROOT / "README.md", ROOT / "doc" / "performance.md")}
    out = tmp_path / "bench"
    done = subprocess.run(
        [sys.executable, "-m", "halfcar_ros.bench", "--out", str(out), "--quick", "--only", "offline,bag"],
        capture_output=True, text=True, timeout=600, cwd=ROOT,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    results = json.loads((out / "results.json").read_text())
    assert set(results["sections"]) == {"offline", "bag"} and results["machine"]["commit"]
    assert results["sections"]["offline"]["bare_plant_realtime_factor"] > 0
    assert "## offline" in (out / "results.md").read_text()
    assert (out / "bench.png").read_bytes()[:4] == b"\x89PNG"
    assert {path: path.read_bytes() for path in pages} == pages  # not a whole run: the pages are not rewritten


def test_an_unknown_section_is_one_line_and_exit_2(tmp_path: Path) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "halfcar_ros.bench", "--out", str(tmp_path / "b"), "--only", "offline,gpu"],
        capture_output=True, text=True, timeout=120, cwd=ROOT,
    )  # fmt: skip
    assert done.returncode == 2
    assert done.stderr == "bench: error: unknown section(s) ['gpu']; allowed: " + (
        "offline, bag, graph, recorder, sweep, two_hosts\n"
    )
