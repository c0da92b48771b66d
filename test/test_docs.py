"""The README and doc/ stay in step with the code they document, and every link in them resolves."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from halfcar_ros.core.params import markdown_table
from halfcar_ros.nodes.local_params import node_local_markdown
from halfcar_ros.topics import LAYOUTS

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "doc"
PAGES = [ROOT / "README.md", ROOT / "CHANGELOG.md", *sorted(DOC.glob("*.md"))]
LINK = re.compile(r"(?<!!)\[[^\]]*\]\(([^)\s]+)\)")
FENCE = re.compile(r"^(```|~~~).*?^\1", re.MULTILINE | re.DOTALL)


def text(path: Path) -> str:
    return path.read_text(encoding="utf-8")


def prose(path: Path) -> str:
    """The page without its fenced code blocks and inline code."""
    return re.sub(r"`[^`\n]*`", "", FENCE.sub("", text(path)))


def anchors(path: Path) -> set[str]:
    """GitHub's heading anchors of a markdown page: lower case, punctuation dropped, spaces to '-'."""
    seen: dict[str, int] = {}
    out: set[str] = set()
    for line in FENCE.sub("", text(path)).splitlines():
        m = re.match(r"#{1,6}\s+(.*?)\s*#*\s*$", line)
        if not m:
            continue
        slug = re.sub(r"[^\w\- ]", "", m.group(1).lower()).replace(" ", "-")
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        out.add(slug if n == 0 else f"{slug}-{n}")
    return out


def test_parameter_table_is_generated_from_the_schema() -> None:
    assert markdown_table() in text(DOC / "parameters.md"), "run scripts/update_docs.py"


def test_node_local_table_is_generated_from_the_nodes_table() -> None:
    assert node_local_markdown() in text(DOC / "parameters.md"), "run scripts/update_docs.py"


def test_every_topic_field_is_documented() -> None:
    page = text(DOC / "topics.md")
    for layout in LAYOUTS.values():
        row = next(line for line in page.splitlines() if line.startswith(f"| `{layout.name}` |"))
        documented = set(re.findall(r"`([^`]+)`", row)[1:])
        names = {name.strip() for item in documented for name in item.split(",")}
        missing = [f for f in layout.fields if f not in names]
        assert not missing, f"{layout.name}: doc/topics.md lacks {missing}"


def test_first_two_commands_are_demo_and_test() -> None:
    block = text(ROOT / "README.md").split("```bash", 1)[1].split("```", 1)[0]
    commands = [line.split("#")[0].strip() for line in block.strip().splitlines()]
    assert commands[:2] == ["make demo", "make test"]
    assert "make test" in text(ROOT / ".ci" / "run")


def test_readme_is_short() -> None:
    assert len(text(ROOT / "README.md").splitlines()) <= 150


def test_bench_block_has_its_markers_once() -> None:
    page = text(DOC / "performance.md")
    assert page.count("<!-- bench:begin -->") == 1 and page.count("<!-- bench:end -->") == 1
    assert page.index("<!-- bench:begin -->") < page.index("<!-- bench:end -->")


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_resolves(page: Path) -> None:
    broken = []
    for target in LINK.findall(FENCE.sub("", text(page))):
        if re.match(r"[a-z]+:", target):
            continue  # an absolute URL
        file_part, _, anchor = target.partition("#")
        linked = (page.parent / file_part).resolve() if file_part else page
        if not linked.exists():
            broken.append(f"{target}: no such file")
        elif anchor and linked.suffix == ".md" and anchor not in anchors(linked):
            broken.append(f"{target}: no heading '{anchor}' in {linked.relative_to(ROOT)}")
    assert not broken, f"{page.relative_to(ROOT)}: " + "; ".join(broken)


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_page_narrates_the_projects_own_history(page: Path) -> None:
    phrases = [("this", "session"), ("sessions?", r"\d"), ("round", r"\d"), ("earlier", "we"), ("we", "tried"),
               ("tried", "and", "dropped")]  # fmt: skip
    history = re.compile(r"\b(" + "|".join(r"\s+".join(words) for words in phrases) + r")\b", re.I)
    found = history.findall(prose(page))
    assert not found, f"{page.relative_to(ROOT)}: {found} (history belongs in the commit messages)"
