"""Which files make a bag: a rosbag2 directory's finished ``metadata.yaml`` and its MCAP files.

The readers (:mod:`~halfcar_ros.bag.reader`, :mod:`~halfcar_ros.bag.stream`, the player's index)
accept a complete bag only; a recording cut short (no or a provisional ``metadata.yaml``) is
refused with a pointer to ``bag_repair``, which reads such a folder itself.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from halfcar_ros.bag.metadata import PROVISIONAL_MARK, load_metadata_text
from halfcar_ros.bag.writer import BagError


def bag_files(path: str | os.PathLike[str]) -> tuple[Path, dict[str, Any], list[Path]]:
    """(bag dir, metadata map, MCAP files) of a bag directory, or of a single ``.mcap`` file."""
    p = Path(path)
    if p.is_file():
        return p.parent, {}, [p]
    if not p.is_dir():
        raise BagError(p, "no such bag (neither a bag directory nor an .mcap file)")
    meta_path = p / "metadata.yaml"
    if not meta_path.is_file():
        if (p / "summary.json").is_file() and not any(p.glob("*.mcap")):
            raise BagError(
                p, "a run_graph folder with no bag (run with --no-record?): only logs and summaries, nothing to analyse"
            )
        raise BagError(p, "no metadata.yaml: not a complete rosbag2 bag (a crashed recording? run bag_repair)")
    text = meta_path.read_text(encoding="utf-8")
    if text.startswith(PROVISIONAL_MARK):
        raise BagError(p, "metadata.yaml is provisional: the recording did not finish; run bag_repair on it")
    try:
        info = load_metadata_text(text, str(meta_path))
    except ValueError as exc:
        raise BagError(p, str(exc)) from None
    if info.get("storage_identifier") != "mcap":
        raise BagError(p, f"storage {info.get('storage_identifier')!r} is not supported (only mcap)")
    files = [p / Path(f).name for f in info.get("relative_file_paths") or []]
    missing = [str(f) for f in files if not f.is_file()]
    if not files or missing:
        raise BagError(p, f"bag files missing: {', '.join(missing) or 'none listed'}")
    return p, info, files
