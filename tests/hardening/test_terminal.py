"""The terminal: Ctrl-D on a terminal re-asks (only a pipe's end ends the session), attempts are counted
apart from interrupted ones, "0" and "-" are no preference answers, the abort confirmation says what happened,
``status`` counts a killed attempt at once, and ``--gui`` is shown as a flag."""

from __future__ import annotations

import io

import pytest

from study.errors import UserError
from study.protocol import LikertItem, Questionnaire
from study.session import Decision, Step, StepKind, TerminalExperimenter, run_session
from study.storage import StudyStore
from study.survey import TerminalIO, ask_preference, ask_questionnaire
from tests.study_run.helpers import fake_session_kwargs, make_store, terminal


class _Terminal(io.StringIO):
    """Lines typed at a terminal; "" is Ctrl-D on an empty line (a terminal goes on reading after it)."""

    def __init__(self, lines: list[str]) -> None:
        super().__init__()
        self.lines = list(lines)

    def isatty(self) -> bool:
        return True

    def readline(self, *args: object) -> str:
        return self.lines.pop(0) if self.lines else ""


ITEM = Questionnaire((LikertItem("trust", "I trusted it", ("Not at all", "Completely"), True),))


def test_ctrl_d_on_a_terminal_re_asks_the_question():
    out = io.StringIO()
    t = TerminalIO(_Terminal(["", "", "5\n", "y\n"]), out)
    assert ask_questionnaire(t, ITEM, "Treatment I") == {"trust": 5}
    assert out.getvalue().count("Ctrl-D ignored") == 2


def test_the_end_of_a_pipe_still_ends_the_session():
    t, _ = terminal([])
    with pytest.raises(UserError, match="input ended"):
        ask_questionnaire(t, ITEM, "Treatment I")


@pytest.mark.parametrize("slip", ["0", "-"])
def test_zero_and_dash_are_re_asked_at_the_preference(slip):
    t, out = terminal([slip, "none", "", "y"])
    assert ask_preference(t, "Which?", ("I", "II", "III")).choice == "none"
    assert "none / no preference for no preference" in out.getvalue()
    t, _ = terminal([slip, "no preference", "", "y"])
    assert ask_preference(t, "Which?", ("I", "II", "III")).choice == "none"


STEP = Step("task/t/sag/attempt", StepKind.ATTEMPT, "task", "t", "sag", 1, "Treatment II", 60.0, 3)


def test_the_abort_confirmation_says_what_happened():
    t, out = terminal(["a", "no", "a", "yes"])
    assert TerminalExperimenter(t, lambda text, step: None).before_attempt(STEP, 1) is Decision.ABORT
    text = out.getvalue()
    assert "not aborted: the session goes on" in text and "aborting: this participant's session ends" in text


def test_the_prompt_counts_attempts_apart_from_interrupted_ones(tmp_path):
    db = make_store(tmp_path)
    with StudyStore.open(db) as store:
        for _ in range(2):  # two attempts cut off by a crash (never finished)
            store.begin_attempt("P01", "warmup", "teleop", phase="practice")
        t, out = terminal(["q"])
        kwargs = fake_session_kwargs()
        outcome = run_session(store, "P01", io=t, **kwargs)
    assert outcome.end.value == "stopped"
    assert "Practice 1 of 1, attempt 1 of 2, 2 interrupted: Enter/s" in out.getvalue()


def test_status_counts_a_killed_attempt_right_after_the_kill(tmp_path, run_cli):
    db = make_store(tmp_path)
    with StudyStore.open(db) as store:
        store.begin_attempt("P01", "warmup", "teleop", phase="practice")  # the process was killed here
        assert store.progress("P01").interrupted == 1
        with store.lock("P01"):  # while a session holds the participant the attempt is running, not cut off
            assert store.progress("P01").interrupted == 0


def test_help_shows_gui_as_a_flag(run_cli):
    code, out, _ = run_cli("run", "--help")
    [line] = [line for line in out.splitlines() if "--gui" in line]
    assert code == 0 and "<bool>" not in line


def test_the_end_of_an_attempt_is_counted_as_its_prompt_counts(tmp_path):
    from tests.study_run.helpers import NO_INPUT

    db = make_store(tmp_path)
    with StudyStore.open(db) as store:
        store.begin_attempt("P01", "warmup", "teleop", phase="practice")  # cut off by a crash
        t, out = terminal(["", "q"])
        # The store numbers the repeat 2 (it is the step's second attempt row); it runs out of time.
        outcome = run_session(store, "P01", io=t, **fake_session_kwargs({("practice/1", 2): NO_INPUT}))
    assert outcome.end.value == "stopped"
    text = out.getvalue()
    assert "Practice 1 of 1, attempt 1 of 2, 1 interrupted: Enter/s" in text
    assert "Attempt 1 of 2 ended: failure (time limit (25 s))." in text and "Attempt 2" not in text


def test_a_key_held_past_the_end_of_an_attempt_never_reaches_the_next_prompt():
    """The participant keeps an arrow key down after a success: its repeats go on arriving after the prompt's
    flush. The prompt waits until they stop (echo off, thrown away), then reads only what is typed after."""
    import os
    import pty
    import threading
    import time

    from study.survey import KEYS_QUIET_S

    master, slave = pty.openpty()
    stdin = os.fdopen(slave, "r", closefd=False)
    out = io.StringIO()
    held_s = 0.6

    def participant():
        os.write(master, b"\x1b[A" * 5)  # already pending when the prompt comes
        end = time.monotonic() + held_s
        while time.monotonic() < end:  # still held: a repeat every 30 ms
            os.write(master, b"\x1b[A")
            time.sleep(0.03)
        while "answer" not in out.getvalue():  # let go; types the answer once the prompt shows
            time.sleep(0.01)
        os.write(master, b"s\n")

    thread = threading.Thread(target=participant, daemon=True)
    try:
        started = time.monotonic()
        thread.start()
        time.sleep(0.05)
        answer = TerminalIO(stdin, out).ask("answer: ")
        waited = time.monotonic() - started
        thread.join(5)
    finally:
        stdin.close()
        os.close(master)
        os.close(slave)
    assert answer == "s"
    assert waited >= held_s + KEYS_QUIET_S * 0.9


def test_arrow_keys_pressed_at_a_prompt_are_no_part_of_the_answer():
    t, _ = terminal(["\x1b[A\x1b[A6\x1bOB"])
    assert t.ask("answer: ") == "6"
