#!/usr/bin/env python3
"""Regenerate the parameter table of doc/parameters.md from the schema (halfcar_ros/core/params.py).

    .venv/bin/python scripts/update_docs.py          # rewrite doc/parameters.md in place
    .venv/bin/python scripts/update_docs.py --check  # exit 1 if doc/parameters.md is out of date
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from halfcar_ros.core.params import markdown_table  # noqa: E402

PAGE = ROOT / "doc" / "parameters.md"
BEGIN = "<!-- PARAMETERS:BEGIN -->"
END = "<!-- PARAMETERS:END -->"


def rendered(page: str) -> str:
    """``page`` with the text between the markers replaced by the schema's table."""
    head, rest = page.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{BEGIN}\n{markdown_table()}\n{END}{tail}"


def main() -> int:
    text = PAGE.read_text(encoding="utf-8")
    new = rendered(text)
    if "--check" in sys.argv:
        if new != text:
            print(f"{PAGE.relative_to(ROOT)}: the parameter table is out of date: run scripts/update_docs.py",
                  file=sys.stderr)
            return 1
        return 0
    PAGE.write_text(new, encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
