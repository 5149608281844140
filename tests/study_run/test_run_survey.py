"""The terminal questionnaire, preference and experimenter prompts on injected streams."""

from __future__ import annotations

import io

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from study.errors import UserError
from study.protocol import LikertItem, Questionnaire
from study.session import Decision, Step, StepKind, TerminalExperimenter
from study.survey import TerminalIO, ask_preference, ask_questionnaire

ITEMS = Questionnaire((
    LikertItem("helpfulness", "How helpful was the robot?", ("Not at all helpful", "Very helpful"), True),
    LikertItem("frustration", "How frustrating was it?", ("Not at all", "Extremely"), False),
    LikertItem("trust", "How trustworthy was the robot?", ("Not at all", "Completely"), True),
))


def terminal(lines):
    out = io.StringIO()
    return TerminalIO(io.StringIO("".join(f"{line}\n" for line in lines)), out), out


def test_answers_back_and_summary_change():
    t, out = terminal(["5", "b", "6", "2", "9", "x", "3", "n", "1", "7", "y"])
    answers = ask_questionnaire(t, ITEMS, "Treatment II")
    assert answers == {"helpfulness": 7, "frustration": 2, "trust": 3}
    text = out.getvalue()
    assert "Treatment II, question 1 of 3" in text and "1 = Not at all helpful" in text
    assert text.count("please type one whole number from 1 to 7") == 2


def test_the_questionnaires_own_scale_is_asked_and_enforced():
    five = Questionnaire(ITEMS.items[:1], scale_min=0, scale_max=4)
    t, out = terminal(["5", "7", "0", "y"])
    assert ask_questionnaire(t, five, "Treatment I") == {"helpfulness": 0}
    text = out.getvalue()
    assert "0 = Not at all helpful   ...   4 = Very helpful" in text and "your answer (0-4)" in text
    assert text.count("please type one whole number from 0 to 4") == 2


def test_back_on_the_first_item_is_refused_kindly():
    t, out = terminal(["b", "4", "4", "4", "y"])
    assert ask_questionnaire(t, ITEMS, "Treatment I") == {"helpfulness": 4, "frustration": 4, "trust": 4}
    assert "nothing to go back to" in out.getvalue()


def test_end_of_input_is_a_clean_user_error():
    t, _ = terminal(["5"])
    with pytest.raises(UserError, match="input ended"):
        ask_questionnaire(t, ITEMS, "Treatment I")


def test_preference_by_label_number_or_none_with_comment():
    t, out = terminal(["maybe", "2", "  liked it  ", "y"])
    answer = ask_preference(t, "Which did you prefer?", ("I", "II", "III"))
    assert (answer.choice, answer.comment) == ("II", "liked it")
    assert "Treatment I   Treatment II   Treatment III" in out.getvalue()
    t, _ = terminal(["treatment iii", "", "n", "none", "", "y"])
    assert ask_preference(t, "Which?", ("I", "II", "III")).choice == "none"


VALID = {str(v) for v in range(1, 8)} | {"b", "<"}
junk = st.text(
    # no line breaks: one drawn string is one typed line
    alphabet=st.characters(blacklist_categories=("Cs",), blacklist_characters="\n\r\x0b\x0c\x1c\x1d\x1e\x85"),
    max_size=12,
).filter(lambda s: s.strip().lower() not in VALID and s.strip() not in VALID)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(junk, min_size=1, max_size=4), st.lists(st.integers(1, 7), min_size=3, max_size=3))
def test_any_string_is_re_asked_and_never_kept(noise, values):
    lines = []
    for v in values:
        lines += [*noise, str(v)]
    summary_noise = [n for n in noise if n.strip().lower() not in ("y", "yes", "n", "no")]
    # junk at the summary, then "n", junk at "which question", item 1, junk at its re-ask, then 4, then "y"
    lines += [*summary_noise, "n", *noise, "1", *noise, "4", "y"]
    t, out = terminal(lines)
    expected = dict(zip(ITEMS.item_ids, values, strict=True))
    expected["helpfulness"] = 4
    assert ask_questionnaire(t, ITEMS, "Treatment I") == expected
    assert "Traceback" not in out.getvalue()


choice_junk = junk.filter(
    lambda s: s.strip().upper().removeprefix("TREATMENT ").strip() not in {"I", "II", "III", "1", "2", "3", "NONE",
                                                                         "NO PREFERENCE", "0", "-"}
)  # fmt: skip


@settings(max_examples=40, deadline=None)
@given(st.lists(choice_junk, min_size=1, max_size=4))
def test_preference_re_asks_any_other_string(noise):
    t, _ = terminal([*noise, "III", "ok", "y"])
    assert ask_preference(t, "Which?", ("I", "II", "III")).choice == "III"


STEP = Step("task/t/sag/attempt", StepKind.ATTEMPT, "task", "t", "sag", 1, "Treatment II", 60.0, 2)


@settings(max_examples=60, deadline=None)
@given(st.lists(junk.filter(lambda s: s.strip().lower() not in {"", "s", "start", "n", "q", "a", "r", "m"}),
                max_size=5))  # fmt: skip
def test_experimenter_prompt_re_asks_junk_and_stores_nothing(noise):
    notes = []
    t, out = terminal([*noise, "s"])
    exp = TerminalExperimenter(t, lambda text, step: notes.append(text))
    assert exp.before_attempt(STEP, 1) is Decision.START
    assert notes == []
    assert out.getvalue().count("please type Enter (or s), n, q or a") == len(noise)
    t, _ = terminal([*noise, "r"])
    assert TerminalExperimenter(t, lambda *a: notes.append(a)).after_failure(STEP, None, True) is Decision.RETRY
    assert notes == []


def test_experimenter_note_stop_abort_and_no_retry_when_used_up():
    notes = []
    t, out = terminal(["n", "camera bumped", "a", "no", "q"])
    exp = TerminalExperimenter(t, lambda text, step: notes.append((text, step.key)))
    assert exp.before_attempt(STEP, 1) is Decision.STOP
    assert notes == [("camera bumped", STEP.key)]
    t, _ = terminal(["a", "yes"])
    assert TerminalExperimenter(t, notes.append).before_attempt(STEP, 1) is Decision.ABORT
    t, out = terminal(["r", "m"])
    assert TerminalExperimenter(t, notes.append).after_failure(STEP, None, False) is Decision.ACCEPT_FAILURE
    assert "no attempts left" in out.getvalue() and "please type m, n, q or a" in out.getvalue()


@pytest.mark.parametrize("keys", ["\x1b", "\x1b[A", "\x1b[B\x1b[D"])
def test_a_line_of_only_arrow_keys_at_the_experimenter_prompt_is_not_enter(keys):
    # A stray key then Enter must not start an attempt: it is re-asked like any other junk; Enter alone starts.
    t, out = terminal([keys, ""])
    exp = TerminalExperimenter(t, lambda text, step: None)
    assert exp.before_attempt(STEP, 1) is Decision.START
    assert out.getvalue().count("please type Enter (or s), n, q or a") == 1
