#!/usr/bin/env python3
"""Regenerate the parameter tables of doc/parameters.md: the schema's (halfcar_ros/core/param_schema.py) and the
node-local one (halfcar_ros/nodes/local_params.py).

    .venv/bin/python scripts/update_docs.py          # rewrite doc/parameters.md in place
    .venv/bin/python scripts/update_docs.py --check  # exit 1 if doc/parameters.md is out of date
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from halfcar_ros.core.params import markdown_table  # noqa: E402
from halfcar_ros.nodes.local_params import node_local_markdown  # noqa: E402

PAGE = ROOT / "doc" / "parameters.md"
#: (begin marker, end marker, the table between them)
BLOCKS = (
    ("<!-- PARAMETERS:BEGIN -->", "<!-- PARAMETERS:END -->", markdown_table),
    ("<!-- NODE_LOCAL:BEGIN -->", "<!-- NODE_LOCAL:END -->", node_local_markdown),
)


def rendered(page: str) -> str:
    """``page`` with the text between each pair of markers replaced by its table."""
    for begin, end, table in BLOCKS:
        head, rest = page.split(begin, 1)
        _, tail = rest.split(end, 1)
        page = f"{head}{begin}\n{table()}\n{end}{tail}"
    return page


def main() -> int:
    text = PAGE.read_text(encoding="utf-8")
    new = rendered(text)
    if "--check" in sys.argv:
        if new != text:
            print(
                f"{PAGE.relative_to(ROOT)}: a parameter table is out of date: run scripts/update_docs.py",
                file=sys.stderr,
            )
            return 1
        return 0
    PAGE.write_text(new, encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
