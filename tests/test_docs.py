"""The documents hold together: every relative link of README.md, CONTRIBUTING.md and docs/*.md
points at a file that exists (and at a heading of it, where the link names one), every block
marked to run is one that tests/test_readme.py runs, the README stays a map, and no document is
a logbook."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from tests.conftest import ROOT

MARK = "<!-- runs as written: tests/test_readme.py -->"


def documents() -> list[Path]:
    return [ROOT / "README.md", ROOT / "CONTRIBUTING.md", *sorted((ROOT / "docs").glob("*.md"))]


def _unfenced(text: str) -> str:
    """The text outside fenced code blocks."""
    return re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)


def _prose(text: str) -> str:
    """The text outside code blocks and inline code (where a link is not a link)."""
    return re.sub(r"`[^`\n]*`", "", _unfenced(text))


def links(text: str) -> list[str]:
    """Targets of markdown links and images, and of reference definitions (``[x]: target``)."""
    prose = _prose(text)
    return re.findall(r"!?\[[^\]]*\]\(([^)\s]+)\)", prose) + re.findall(r"^\[[^\]]+\]:\s*(\S+)", prose, re.M)


def anchor(heading: str) -> str:
    """GitHub's id of a heading: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower().replace("`", "")).replace(" ", "-")


def anchors(path: Path) -> set[str]:
    return {anchor(h) for h in re.findall(r"^#{1,6} (.+)$", _unfenced(path.read_text()), re.M)}


def broken_links(path: Path) -> list[str]:
    broken = []
    for target in links(path.read_text()):
        if re.match(r"[a-z]+:", target):  # https:, mailto: ...: not this repository's
            continue
        file, _, fragment = target.partition("#")
        dest = (path.parent / file).resolve() if file else path
        if not dest.exists():
            broken.append(f"{target} (no such file)")
        elif fragment and dest.suffix == ".md" and fragment not in anchors(dest):
            broken.append(f"{target} (no such heading in {dest.name})")
    return broken


@pytest.mark.parametrize("doc", documents(), ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_relative_link_points_at_an_existing_file(doc):
    assert broken_links(doc) == []


def test_the_link_check_sees_a_missing_file_and_a_missing_heading(tmp_path):
    (tmp_path / "a.md").write_text("# A title\n\n## Second `part`: here\n")
    doc = tmp_path / "b.md"
    doc.write_text(
        "[ok](a.md) [ok](a.md#second-part-here) [ok](#b) ![gone](img/x.png) [gone](a.md#third)\n"
        "`[code](not-a-link.md)`\n```\n[fenced](nor-this.md)\n```\n[ref]: missing.md\n# B\n"
    )
    assert broken_links(doc) == [
        "img/x.png (no such file)",
        "a.md#third (no such heading in a.md)",
        "missing.md (no such file)",
    ]


@pytest.mark.parametrize("doc", documents(), ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_marked_block_is_one_the_readme_test_runs(doc):
    text = doc.read_text()
    marked = len(re.findall(rf"^{re.escape(MARK)}$", text, re.M))
    runnable = len(re.findall(re.escape(MARK) + r"\s*```(?:bash|python)\n", text))
    assert marked == runnable, f"{doc.name}: a marked block that is not ```bash or ```python"


def test_the_readme_is_a_map_with_the_two_commands_and_the_quickstart_first():
    text = (ROOT / "README.md").read_text()
    lines = text.splitlines()
    assert len(lines) <= 250
    assert "make install demo     # create .venv/" in text and "\nmake test             # run" in text
    quickstart = next(i for i, line in enumerate(lines) if line.startswith("## Quickstart"))
    assert quickstart < 40, "the quickstart starts on the first screen"
    assert "make test" in (ROOT / ".ci/run").read_text()


def test_no_document_is_a_logbook():
    for doc in documents():
        found = re.findall(r"\b(?:this|earlier|last|latest|previous) sessions?\b", doc.read_text(), re.I)
        assert not found, f"{doc.name}: {found}"
