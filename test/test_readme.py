"""The README stays in step with the code it documents."""

from __future__ import annotations

import re
from pathlib import Path

from halfcar_ros.core.params import markdown_table
from halfcar_ros.topics import LAYOUTS

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")


def test_parameter_table_is_generated_from_the_schema() -> None:
    assert markdown_table() in README, "run scripts/update_readme.py"


def test_every_topic_field_is_documented() -> None:
    for layout in LAYOUTS.values():
        row = next(line for line in README.splitlines() if line.startswith(f"| `{layout.name}` |"))
        documented = set(re.findall(r"`([^`]+)`", row)[1:])
        names = {name.strip() for item in documented for name in item.split(",")}
        missing = [f for f in layout.fields if f not in names]
        assert not missing, f"{layout.name}: README lacks {missing}"


def test_first_two_commands_are_demo_and_test() -> None:
    block = README.split("```bash", 1)[1].split("```", 1)[0]
    commands = [line.split("#")[0].strip() for line in block.strip().splitlines()]
    assert commands[:2] == ["make demo", "make test"]
    assert "make test" in (ROOT / ".ci" / "run").read_text(encoding="utf-8")
