"""One ``run_graph`` run for a bench section: its ``summary.json``, its error line, and its folder kept if it failed.

Each run goes into a temporary folder.  A run that succeeded leaves nothing behind; a failed one's
folder (the nodes' logs and summaries, the bag) is kept for a person to read, its path printed on
stderr and returned, since a bench's failed run is otherwise known only by its error line.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

#: the longest one bench run may take [s]
RUN_TIMEOUT_S = 600


@dataclass
class GraphRun:
    """``summary``: the run's ``summary.json``; ``failed``: None or its error line; ``kept``: a failed run's folder."""

    summary: dict[str, Any]
    failed: str | None
    kept: str | None


def run_graph_once(args: Sequence[str], what: str, record: bool, error: type[Exception] = RuntimeError) -> GraphRun:
    """``run_graph ARGS --out <a temporary folder>``; raises ``error`` if it wrote no summary (nothing to measure)."""
    from halfcar_ros.graph.processes import package_lib_dir

    tmp = tempfile.mkdtemp(prefix="bench_graph_")
    out = Path(tmp) / "run"
    keep = True  # also when run_graph itself does not return (the timeout)
    try:
        result = subprocess.run(
            [str(package_lib_dir() / "run_graph"), *args, "--out", str(out)],
            capture_output=True,
            text=True,
            timeout=RUN_TIMEOUT_S,
        )
        keep = result.returncode != 0
        path = out / "logs" / "summary.json" if record else out / "summary.json"
        if not path.is_file():
            raise error(f"run_graph {what} failed and wrote no summary: {result.stderr.strip()[-2000:]}")
        summary: dict[str, Any] = json.loads(path.read_text())
    finally:
        if keep:
            print(f"[bench] the failed {what} run's folder is kept: {tmp}", file=sys.stderr, flush=True)
        else:
            shutil.rmtree(tmp, ignore_errors=True)
    failed = None if result.returncode == 0 else (summary["run"].get("error") or f"exit {result.returncode}")
    return GraphRun(summary, failed, tmp if keep else None)
