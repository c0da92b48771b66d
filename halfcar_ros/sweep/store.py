"""A sweep's output folder: finished chunks as part files, resume, and the merged results.

    DIR/sweep.json              the grid's digest and size (a rerun must be the same sweep)
    DIR/parts/chunk-000042.parquet   one finished task, written atomically (temporary name, rename)
    DIR/results.parquet, DIR/results.csv   all parts, in scenario order, once every chunk is done

A rerun of the same command skips the chunks whose part exists (resume); an interrupted sweep
leaves only whole parts.  Merging streams part by part (pyarrow's ParquetWriter, CSV appended), so
a sweep's memory does not grow with its size.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from halfcar_ros.core.params import ParamError


class Store:
    """The output folder of one sweep (see the module docstring)."""

    def __init__(self, out: Path, digest: str, size: int, chunks: int, source: str) -> None:
        self.out = out
        self.parts = out / "parts"
        manifest = out / "sweep.json"
        want = {"grid_digest": digest, "scenarios": size, "chunks": chunks}
        if manifest.is_file():
            have = json.loads(manifest.read_text())
            if {k: have.get(k) for k in want} != want:
                raise ParamError(
                    source,
                    "",
                    f"--out {out} holds a sweep of another grid (or base file); remove it or pick a new folder",
                )
        elif out.exists() and (not out.is_dir() or any(out.iterdir())):
            raise ParamError(source, "", f"--out {out} exists and is not a sweep folder; pick a new folder")
        self._manifest = (manifest, want)

    def _prepare(self) -> None:
        """The folder and its manifest, at the first write (a sweep that fails to start leaves nothing)."""
        manifest, want = self._manifest
        self.parts.mkdir(parents=True, exist_ok=True)
        if not manifest.is_file():
            tmp = manifest.with_suffix(".tmp")
            tmp.write_text(json.dumps(want, indent=1) + "\n")
            os.replace(tmp, manifest)

    def part(self, chunk: int) -> Path:
        return self.parts / f"chunk-{chunk:06d}.parquet"

    def finished(self) -> set[int]:
        """Chunk ids with a part on disk."""
        if not self.parts.is_dir():
            return set()
        return {int(p.stem.split("-")[1]) for p in self.parts.glob("chunk-*.parquet")}

    def write(self, chunk: int, rows: pd.DataFrame) -> None:
        """Store one finished chunk atomically."""
        self._prepare()
        tmp = self.parts / f".chunk-{chunk:06d}.{os.getpid()}.tmp"
        rows.to_parquet(tmp, index=False)
        os.replace(tmp, self.part(chunk))

    def merge(self, chunks: int) -> tuple[Path, Path]:
        """results.parquet and results.csv from every part, in chunk order, streamed."""
        self._prepare()
        paths = [self.part(i) for i in range(chunks)]
        columns: list[str] = []
        types: dict[str, pa.DataType] = {}
        for path in paths:
            for f in pq.read_schema(path):
                if f.name not in types:
                    columns.append(f.name)
                    types[f.name] = f.type
                elif pa.types.is_null(types[f.name]):
                    types[f.name] = f.type
        schema = pa.schema([(c, pa.float64() if pa.types.is_null(types[c]) else types[c]) for c in columns])
        parquet, csv = self.out / "results.parquet", self.out / "results.csv"
        tmp_parquet, tmp_csv = parquet.with_suffix(".parquet.tmp"), csv.with_suffix(".csv.tmp")
        with pq.ParquetWriter(tmp_parquet, schema) as writer, tmp_csv.open("w", encoding="utf-8") as text:
            for i, path in enumerate(paths):
                frame = pd.read_parquet(path).reindex(columns=columns)
                writer.write_table(pa.Table.from_pandas(frame, schema=schema, preserve_index=False))
                frame.to_csv(text, header=i == 0, index=False, lineterminator="\n")
        os.replace(tmp_parquet, parquet)
        os.replace(tmp_csv, csv)
        return parquet, csv
