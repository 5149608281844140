"""``vosa-study run --gui --input keyboard`` under a virtual X display (Xvfb) with xdotool (skipped where
either is missing): the keys come from the participant's window, not the terminal (standard input is a pipe
here, so the terminal could not give any); Up held there for 2 s drives the arm forward for as long, and the
attempt's input counts it."""

from __future__ import annotations

import shutil
import subprocess
import time
from pathlib import Path

import pytest

from study.protocol import load_protocol
from study.storage import StudyStore
from tests.study_run.cli_driver import Cli
from tests.support.xvfb import virtual_display

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(shutil.which("Xvfb") is None or shutil.which("xdotool") is None, reason="needs Xvfb, xdotool"),
]
DATA = Path(__file__).resolve().parents[1] / "study_run" / "data"
TIME_LIMIT_S = 6


def _short_study(tmp_path: Path) -> Path:
    """The session tests' protocol with a 6 s practice, enrolled P01."""
    text = (DATA / "run-short.toml").read_text()
    practice = text.index("[practice.warmup]")
    limit = text.index("time_limit_s = 25", practice)
    text = text[:limit] + f"time_limit_s = {TIME_LIMIT_S}" + text[limit + len("time_limit_s = 25") :]
    (tmp_path / "run-short.toml").write_text(text)
    (tmp_path / "scenes").symlink_to(DATA / "scenes")
    db = tmp_path / "runshort.db"
    with StudyStore.create(db, load_protocol(tmp_path / "run-short.toml")) as store:
        store.enroll("P01")
    return db


def _xdotool(display: str, *args: str) -> str:
    done = subprocess.run(["xdotool", *args], env={"DISPLAY": display}, capture_output=True, text=True, timeout=10)
    return done.stdout


def test_run_gui_keyboard_takes_the_keys_from_the_participants_window(tmp_path, monkeypatch):
    db = _short_study(tmp_path)
    with virtual_display(960, 640) as (display_name, _framebuffer):
        monkeypatch.setenv("DISPLAY", display_name)
        monkeypatch.delenv("SDL_VIDEODRIVER", raising=False)
        cli = Cli("run", "P01", "--world", "sim", "--input", "keyboard", "--gui", "--db", str(db))
        try:
            cli.wait_for("Practice 1 of 1, attempt 1", timeout=90)
            window = ""
            deadline = time.monotonic() + 20
            while not window and time.monotonic() < deadline:
                window = (_xdotool(display_name, "search", "--class", "window.py").split() or [""])[0]
                time.sleep(0.2)
            assert window, "the participant's window is not on the display"
            cli.send("")  # start the attempt
            cli.wait_for("keys: arrows", timeout=60)  # the legend: the attempt's device is open
            time.sleep(0.5)
            _xdotool(display_name, "windowfocus", "--sync", window)
            _xdotool(display_name, "keydown", "--window", window, "Up")
            time.sleep(2.0)
            _xdotool(display_name, "keyup", "--window", window, "Up")
            cli.wait_for("Attempt 1 of 2 ended", timeout=60)  # the prompt counts as "attempt 1 of 2" does
            cli.send("q")
            assert cli.finish(60) == 0, cli.output
        finally:
            if cli.proc.poll() is None:
                cli.kill()
    with StudyStore.open(db) as store:
        attempt = store.attempts("P01")[0]
        rows = store.trajectory(attempt.id)
    forward = rows[-1]["ee_x"] - rows[0]["ee_x"]
    # 10 x the seconds at full deflection: about 20 for 2 s at real-time pace; a loaded machine simulates
    # fewer ticks than the wall clock's (never more), so up to 2 s and the arm's travel to match.
    assert 0.5 <= attempt.input_integral_s <= 2.3, (attempt.input_integral_s, cli.output)
    assert attempt.input_magnitude == pytest.approx(10 * attempt.input_integral_s)
    assert forward == pytest.approx(0.05 * attempt.input_integral_s, abs=0.01), forward  # Up is forward (+x)
    assert attempt.reason.startswith("time limit"), attempt.reason
