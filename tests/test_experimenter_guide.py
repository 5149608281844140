"""docs/experimenter-guide.md as written: every ``sh`` block runs, in the guide's order, in a new temporary folder
holding a fresh copy of the repository's ``protocols/`` and ``tests/study_run/data/``, and a command that fails
fails the test, naming the block.

A block the test does not run carries a mark on the line above it, ``<!-- guide-test: KIND: why -->``, KIND being
``hardware`` (the arm, a controller, a display, a USB stick), ``person`` (someone at the keys, or data only
participants produce) or ``long`` (minutes). ``<!-- guide-test: stdin "..." -->`` gives a block the text typed at
its prompts (backslash escapes as in Python). In place of the long ``make pilot`` the test puts what it leaves
in ``data/`` that the later commands see: a pilot's database (enrolled, not run), which they must skip.
"""

from __future__ import annotations

import ast
import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
GUIDE = ROOT / "docs" / "experimenter-guide.md"
COPIED = ("protocols", "tests/study_run/data")  # what the guide's commands read, at the same relative paths
SKIP_KINDS = ("hardware", "person", "long")
MARK = re.compile(r"<!-- guide-test: (?P<kind>\w+)(?P<rest>.*?) -->")
FENCE = re.compile(r"^```(?P<lang>\S*)\n(?P<body>.*?)^```\n", re.S | re.M)


@dataclass(frozen=True)
class Block:
    """One fenced block of the guide: its language, its text, the line its fence opens on, and its mark."""

    lang: str
    body: str
    line: int
    kind: str = ""  # "" (run), a SKIP_KINDS entry, or "stdin"
    detail: str = ""  # the mark's reason, or the stdin text


def guide_blocks(text: str | None = None) -> list[Block]:
    """Every fenced block of the guide in order, with the mark on the line just above it (if any)."""
    text = GUIDE.read_text(encoding="utf-8") if text is None else text
    blocks = []
    for match in FENCE.finditer(text):
        line = text.count("\n", 0, match.start()) + 1
        before = text[: match.start()].rstrip("\n").rsplit("\n", 1)[-1]
        mark = MARK.fullmatch(before.strip())
        kind, detail = "", ""
        if mark:
            kind, rest = mark["kind"], mark["rest"].strip()
            detail = ast.literal_eval(rest) if kind == "stdin" else rest.removeprefix(":").strip()
        blocks.append(Block(match["lang"], match["body"], line, kind, detail))
    return blocks


def test_every_block_has_a_language_and_every_mark_says_why():
    text = GUIDE.read_text(encoding="utf-8")
    blocks = guide_blocks(text)
    assert [b for b in blocks if b.lang not in ("sh", "text", "toml")] == []
    marks = MARK.findall(text)
    assert len(marks) == sum(1 for b in blocks if b.kind), "a mark that stands above no block"
    for b in blocks:
        if b.kind:
            assert b.lang == "sh", f"line {b.line}: only sh blocks are run, so only they are marked"
            assert b.kind in (*SKIP_KINDS, "stdin"), f"line {b.line}: unknown mark {b.kind!r}"
            assert b.kind == "stdin" or len(b.detail) > 10, f"line {b.line}: a {b.kind} mark must say why"
    assert sum(1 for b in blocks if b.lang == "sh" and b.kind not in SKIP_KINDS) >= 9


def test_the_marks_are_read():
    text = ('x\n<!-- guide-test: hardware: needs the arm on its table -->\n```sh\nrun\n```\n\n'
            '<!-- guide-test: stdin "a\\nb\\n" -->\n```sh\nask\n```\n```text\nout\n```\n')
    hw, ask, out = guide_blocks(text)
    assert (hw.kind, hw.detail, hw.body, hw.line) == ("hardware", "needs the arm on its table", "run\n", 3)
    assert (ask.kind, ask.detail) == ("stdin", "a\nb\n")
    assert (out.lang, out.kind) == ("text", "")


def _stand_in_for_make_pilot(folder: Path) -> None:
    """What ``make pilot`` leaves for the commands after it: data/vosapaper_pilot.db, a pilot's database."""
    from study.pilot import prepare_pilot

    prepare_pilot(folder / "data" / "vosapaper_pilot.db", folder / "protocols" / "paper.toml", participants=1,
                  seed=0)


@pytest.mark.slow
def test_the_guide_runs_as_written(tmp_path: Path):
    for rel in COPIED:
        shutil.copytree(ROOT / rel, tmp_path / rel)
    env = dict(os.environ, COLUMNS="200", PYTHONUNBUFFERED="1")
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"  # this checkout's vosa-study
    ran = 0
    for block in guide_blocks():
        if block.lang != "sh":
            continue
        if block.kind in SKIP_KINDS:
            if "make pilot" in block.body:
                _stand_in_for_make_pilot(tmp_path)
            continue
        stdin = block.detail if block.kind == "stdin" else ""
        done = subprocess.run(["bash", "-e", "-o", "pipefail", "-c", block.body], cwd=tmp_path, env=env,
                              input=stdin, capture_output=True, text=True, timeout=600)
        output = done.stdout + done.stderr
        where = f"docs/experimenter-guide.md, the block at line {block.line}"
        assert done.returncode == 0, f"{where} failed (exit {done.returncode}):\n{block.body}\n{output}"
        assert "Traceback" not in output and "Warning:" not in output, f"{where}:\n{output}"
        ran += 1
    assert ran == sum(1 for b in guide_blocks() if b.lang == "sh" and b.kind not in SKIP_KINDS) >= 9
    # What the guide says these blocks leave behind.
    data = tmp_path / "data"
    assert sorted(p.name for p in data.glob("*.db")) == ["vosapaper.db", "vosapaper_pilot.db"]
    assert (tmp_path / "damaged" / "vosapaper.db").is_file()  # the restore drill moved the study aside
    assert (tmp_path / "backups" / "vosapaper-day3.db").is_file() and (tmp_path / "studies" / "vosa.db").is_file()
    assert (tmp_path / "rehearsal" / "report" / "report.md").is_file()
    assert (tmp_path / "out" / "vosapaper" / "codebook.csv").is_file()
    assert {"pick.png", "view.png"} <= {p.name for p in tmp_path.iterdir()}
    status = subprocess.run(["vosa-study", "status"], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert "data/vosapaper.db: 4 of 18 planned participants enrolled" in status.stdout, status.stdout
