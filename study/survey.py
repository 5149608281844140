"""The terminal questionnaire and preference question.

Works the same on a TTY and on a pipe: every prompt reads one line from the input stream (``sys.stdin`` by
default), so a test or a script can answer a whole session. The end of the input is a clean
``UserError("input ended ...")`` (exit code 2), never a traceback.

Entry, per treatment: each item of the protocol's questionnaire (``study.protocol.Questionnaire``) is asked
in turn, in its order; anything but a whole number on the questionnaire's scale is re-asked with a short hint
and never kept; ``b`` (or ``<``) goes back to the previous item. A summary follows: ``y`` confirms, ``n`` asks
which item to change. The participant sees only the blinded label ("Treatment II"), never a treatment's name.

When answers are stored: nothing is stored until the summary is confirmed; then every item is stored at once,
each in its own transaction (``StudyStore.save_answer``, an upsert), and the questionnaire's step is recorded
done last. A kill before the step is recorded leaves it not done, so the resumed session asks the whole
questionnaire again and the upsert replaces whatever part of it had been stored: a half-stored set is never
taken for a finished one, and nothing is duplicated.
"""

from __future__ import annotations

import io
import os
import re
import select
import sys
import termios
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TextIO

from study.errors import UserError
from study.inputs.keyboard import discard_pending_input
from study.protocol import LikertItem, Questionnaire

INPUT_ENDED = "input ended before the session was finished; run the same command again to resume"
BACK = ("b", "<")
MAX_COMMENT = 2000
# A held key repeats every 30-50 ms: this long without a byte means it was let go.
KEYS_QUIET_S = 0.3
# A key held longer than this still gets its prompt; its repeats are stripped from the answer.
KEYS_SETTLE_MAX_S = 3.0
# Escape sequences (arrow and function keys: ESC [ params final, ESC O x) and a lone ESC.
_KEY_SEQUENCE = re.compile(r"\x1b(?:\[[0-?]*[ -/]*[@-~]|O.|)")


def settle_keys(fd: int, quiet_s: float = KEYS_QUIET_S, max_s: float = KEYS_SETTLE_MAX_S) -> float:
    """Throw away what was typed on terminal ``fd`` and, while keys keep coming (a held arrow key's repeats),
    wait until none came for ``quiet_s`` seconds (at most ``max_s``), with echo off so they never show.

    Returns the seconds it took (next to none when nothing was pending, the usual case); a pipe or a file is
    left alone (0.0).
    """
    if not os.isatty(fd):
        return 0.0
    before = termios.tcgetattr(fd)
    quiet = list(before)
    # Non-canonical: select sees each byte, not only whole lines; no echo: the repeats are not drawn.
    quiet[3] &= ~(termios.ICANON | termios.ECHO)
    quiet[6] = list(before[6])
    quiet[6][termios.VMIN], quiet[6][termios.VTIME] = 0, 0
    start = time.monotonic()
    termios.tcsetattr(fd, termios.TCSANOW, quiet)
    try:
        pending = bool(select.select([fd], [], [], 0)[0])
        while pending and time.monotonic() - start < max_s:
            termios.tcflush(fd, termios.TCIFLUSH)
            pending = bool(select.select([fd], [], [], quiet_s)[0])
        termios.tcflush(fd, termios.TCIFLUSH)
    finally:
        termios.tcsetattr(fd, termios.TCSANOW, before)
    return time.monotonic() - start


def strip_keys(line: str) -> str:
    """``line`` without the escape sequences of arrow and function keys, which mean nothing at any prompt."""
    return _KEY_SEQUENCE.sub("", line)


class TerminalIO:
    """Line-based prompts on injectable streams (standard input and output by default)."""

    def __init__(self, stdin: TextIO | None = None, stdout: TextIO | None = None) -> None:
        self.stdin = sys.stdin if stdin is None else stdin
        self.stdout = sys.stdout if stdout is None else stdout
        self.keys_only = False  # the last answer was only arrow or function keys (``ask`` returned "")

    def say(self, text: str = "") -> None:
        """Print one line (or several) and flush, so a pipe's reader sees it at once."""
        self.stdout.write(text + "\n")
        self.stdout.flush()

    def discard_pending(self) -> None:
        """Throw away keys typed ahead on a terminal (a held arrow key's repeats after an attempt), waiting
        while they keep coming (``settle_keys``); a pipe's or a file's lines are kept, since they are a
        script's answers."""
        try:
            fd = self.stdin.fileno()
        except (AttributeError, OSError, ValueError, io.UnsupportedOperation):
            return
        try:
            settle_keys(fd)
        except termios.error:  # a terminal whose settings cannot be changed (not ours): flush what is there
            discard_pending_input(fd)

    def ask(self, prompt: str) -> str:
        """Show ``prompt`` and return the next line without its line ending.

        Keys typed on a terminal before the prompt showed are discarded first (a key still held is waited
        out), and arrow keys pressed while it is asked are taken out of the answer. The end of a pipe's input
        is a ``UserError`` (the session ends, resumable). On a terminal, Ctrl-D on an empty line only re-asks:
        a stray key must not end a participant's session.
        """
        while True:
            self.discard_pending()
            self.stdout.write(prompt)
            self.stdout.flush()
            line = self.stdin.readline()
            if line != "":
                typed = line.rstrip("\r\n")
                answer = strip_keys(typed)
                self.keys_only = answer == "" and typed.strip() != ""
                return answer
            self.stdout.write("\n")
            if not self._is_terminal():
                raise UserError(INPUT_ENDED)
            self.say("  (Ctrl-D ignored: please type an answer; q at the experimenter's prompt stops the session)")

    def _is_terminal(self) -> bool:
        try:
            return bool(self.stdin.isatty())
        except (AttributeError, ValueError):
            return False


def _parse_score(raw: str, scale: Questionnaire) -> int | None:
    text = raw.strip()
    # ASCII digits only: str.isdigit accepts other scripts' digits and superscripts, which int() may not.
    if not re.fullmatch(r"[0-9]{1,3}", text):
        return None
    value = int(text)
    return value if scale.on_scale(value) else None


def _ask_item(io: TerminalIO, scale: Questionnaire, item: LikertItem, number: int, label: str,
              allow_back: bool) -> int | None:
    """One item until a valid answer on the questionnaire's scale; None when the participant goes back."""
    low, high = scale.scale_min, scale.scale_max
    anchors = ""
    if item.low_anchor or item.high_anchor:
        anchors = f"\n    {low} = {item.low_anchor}   ...   {high} = {item.high_anchor}"
    back = ", b = back" if allow_back else ""
    io.say(f"\n{label}, question {number} of {len(scale.items)}:\n  {item.text}{anchors}")
    while True:
        raw = io.ask(f"  your answer ({low}-{high}{back}): ")
        if raw.strip().lower() in BACK:
            if allow_back:
                return None
            io.say("  this is the first question; there is nothing to go back to")
            continue
        value = _parse_score(raw, scale)
        if value is not None:
            return value
        io.say(f"  please type one whole number from {low} to {high}{back}")


def ask_questionnaire(io: TerminalIO, questionnaire: Questionnaire, label: str) -> dict[str, int]:
    """Ask every item of ``questionnaire`` in its order, then confirm at a summary; returns {item id: answer on
    the questionnaire's scale} once the participant confirms.

    label: the blinded name shown ("Treatment II"). Nothing is stored here: the caller stores the confirmed
    answers (see the module docstring).
    """
    questions = questionnaire.items
    if not questions:
        return {}
    answers: dict[str, int] = {}
    i = 0
    n = len(questions)
    while i < n:
        value = _ask_item(io, questionnaire, questions[i], i + 1, label, allow_back=i > 0)
        if value is None:
            i -= 1
            continue
        answers[questions[i].id] = value
        i += 1
    while True:
        io.say(f"\nYour answers for {label}:")
        for k, q in enumerate(questions, start=1):
            io.say(f"  {k}. {q.text}  ->  {answers[q.id]}")
        raw = io.ask("Are these right? (y = yes, save them; n = change one): ").strip().lower()
        if raw in ("y", "yes"):
            return answers
        if raw not in ("n", "no"):
            io.say("  please type y or n")
            continue
        while True:
            pick = io.ask(f"  which question do you want to change (1-{n}, b = back to the summary): ").strip()
            if pick.lower() in BACK:
                break
            if re.fullmatch(r"[0-9]{1,3}", pick) and 1 <= int(pick) <= n:
                k = int(pick) - 1
                value = _ask_item(io, questionnaire, questions[k], k + 1, label, allow_back=True)
                if value is not None:
                    answers[questions[k].id] = value
                break
            io.say(f"  please type a question number from 1 to {n}, or b")


@dataclass(frozen=True)
class PreferenceAnswer:
    """The confirmed preference: ``choice`` is a blinded label ("I", "II", "III") or "none"; ``comment`` may be ""."""

    choice: str
    comment: str


# The answers that mean "no preference" (the protocol's "none" option). "0" and "-" are not among them: a
# slip of the finger must be re-asked, not stored as a preference.
NONE_ANSWERS: tuple[str, ...] = ("none", "no preference")


def _parse_choice(raw: str, labels: Sequence[str]) -> str | None:
    text = raw.strip().upper()
    if text.startswith("TREATMENT "):
        text = text[len("TREATMENT ") :].strip()
    for k, label in enumerate(labels, start=1):
        if text in (label.upper(), str(k)):
            return label
    if text.lower() in NONE_ANSWERS:
        return "none"
    return None


def ask_preference(io: TerminalIO, question: str, labels: Sequence[str], comment_prompt: str = "") -> PreferenceAnswer:
    """Ask which treatment of the task was preferred (by blinded label) and an optional comment; confirm.

    labels: the blinded labels in position order, e.g. ("I", "II", "III"); "none" is always offered.
    """
    options = ", ".join(f"{label} (or {k})" for k, label in enumerate(labels, start=1))
    while True:
        io.say(f"\n{question}")
        io.say("  " + "   ".join(f"Treatment {label}" for label in labels) + "   or none")
        while True:
            choice = _parse_choice(io.ask("  your choice: "), labels)
            if choice is not None:
                break
            io.say(f"  please type {options}, or {' / '.join(NONE_ANSWERS)} for no preference")
        comment = io.ask(f"  {comment_prompt or 'Any comment? (optional; press Enter to skip)'}: ").strip()
        comment = "".join(ch for ch in comment if ch.isprintable())[:MAX_COMMENT]
        shown = "no preference" if choice == "none" else f"Treatment {choice}"
        io.say(f"\nYou chose: {shown}" + (f"; comment: {comment}" if comment else "; no comment"))
        while True:
            raw = io.ask("Is this right? (y = yes, save it; n = answer again): ").strip().lower()
            if raw in ("y", "yes"):
                return PreferenceAnswer(choice, comment)
            if raw in ("n", "no"):
                break
            io.say("  please type y or n")
