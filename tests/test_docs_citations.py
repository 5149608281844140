"""The repository explains itself: nothing points at a document outside it, and every ``design N.M`` citation
names a section of docs/design.md that exists."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DESIGN = ROOT / "docs" / "design.md"
SKIP = {".venv", ".git", "data", "__pycache__", ".mypy_cache", ".ruff_cache", ".pytest_cache", "build", "dist"}
# Whole words only: the Kortex fakes keep the real API's names of enum members left unset. The bracket keeps
# this line from matching a plain grep for the word.
OUTSIDE = re.compile(r"\bS[P]EC\b|shared/reference|authors-implementation\.md|\.\./shared\b|/work/")
CITATION = re.compile(r"\b[Dd]esign (\d+(?:\.\d+)?)((?:(?:, |-| and )\[?\d+(?:\.\d+)?)*)")
LINK = re.compile(r"design\.md#([\w-]+)")


def _files() -> list[Path]:
    out = []
    for path in ROOT.rglob("*"):
        if path.suffix in (".py", ".md", ".toml") and not SKIP.intersection(path.relative_to(ROOT).parts):
            out.append(path)
    return sorted(out)


def _sections() -> tuple[set[str], set[str]]:
    numbers, anchors = set(), set()
    for line in DESIGN.read_text(encoding="utf-8").splitlines():
        m = re.match(r"#{2,3} (\d+(?:\.\d+)?)\.? ", line)
        if m:
            numbers.add(m.group(1))
            anchors.add(re.sub(r"[^\w\- ]", "", line.lstrip("#").strip().lower()).replace(" ", "-"))
    return numbers, anchors


def test_nothing_points_outside_the_repository() -> None:
    hits = [f"{p.relative_to(ROOT)}:{i}: {line.strip()}"
            for p in _files() if p != Path(__file__).resolve()
            for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1)
            if OUTSIDE.search(re.sub(r"\]\([^)]*design\.md#[^)]*\)", "", line))]
    assert not hits, "\n".join(hits)


@pytest.mark.parametrize("path", _files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_design_citation_names_a_section(path: Path) -> None:
    numbers, anchors = _sections()
    text = path.read_text(encoding="utf-8")
    cited = set()
    for m in CITATION.finditer(text):
        cited.add(m.group(1))
        cited.update(re.findall(r"\d+(?:\.\d+)?", m.group(2)))
    assert cited <= numbers, f"{path.relative_to(ROOT)} cites design {sorted(cited - numbers)}, not in docs/design.md"
    links = set(LINK.findall(text))
    assert links <= anchors, f"{path.relative_to(ROOT)} links to design.md#{sorted(links - anchors)}: no such heading"
