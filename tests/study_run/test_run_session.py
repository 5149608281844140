"""The session runner against the kinematic world, the real protocol loader and the real study database."""

from __future__ import annotations

import pytest

from study.errors import UserError
from study.inputs.base import InputDevice
from study.session import SessionEnd, run_session
from study.storage import StudyStore
from tests.study_run.doubles import reach_scene
from tests.study_run.helpers import NO_INPUT, fake_session_kwargs, make_store, terminal

# practice (1 attempt) + 3 x (attempt, questionnaire) + preference
ANSWERS = {"I": ("6", "2"), "II": ("3", "5"), "III": ("7", "1")}


def full_session_lines() -> list[str]:
    lines = ["n", "participant is left-handed", ""]  # practice: a note, then start
    for label in ("I", "II", "III"):
        lines += ["s", *ANSWERS[label], "y"]
    lines += ["III", "smooth", "y"]
    return lines


def test_whole_session_is_stored_as_typed(tmp_path):
    db = make_store(tmp_path)
    t, out = terminal(full_session_lines())
    with StudyStore.open(db) as store:
        outcome = run_session(store, "P01", io=t, **fake_session_kwargs())
        assert outcome.end is SessionEnd.COMPLETED and outcome.steps_done == outcome.steps_total == 8
        order = store.allocation("P01")["grasp"]
        assert store.completed_steps("P01") == set(store.protocol.step_keys(store.allocation("P01")))
        answers = {(a.treatment, a.item): a.value for a in store.answers("P01")}
        for position, label in enumerate(("I", "II", "III")):
            assert answers[(order[position], "helpfulness")] == int(ANSWERS[label][0])
            assert answers[(order[position], "frustration")] == int(ANSWERS[label][1])
        (pref,) = store.preferences("P01")
        assert (pref.preference, pref.treatment, pref.comment) == ("III", order[2], "smooth")
        attempts = store.attempts("P01")
        assert [a.outcome for a in attempts] == ["success"] * 4
        assert [a.phase for a in attempts] == ["practice", "task", "task", "task"]
        assert all(a.completion_time_s == pytest.approx(2.6) for a in attempts)
        assert all(a.input_magnitude == pytest.approx(20) for a in attempts)
        assert len(store.trajectory(attempts[1].id)) == 26
        notes = [e.payload for e in store.events("P01") if e.kind == "note"]
        assert notes == [{"text": "participant is left-handed", "step": "practice/1"}]
    text = out.getvalue()
    for name in ("teleop", "sag", "vosa"):
        assert name not in text.lower()
    assert "Treatment III" in text and "complete" in text


def test_failure_then_retry_keeps_both_attempts(tmp_path):
    db = make_store(tmp_path)
    scripts = {("practice/1", 1): NO_INPUT}  # times out (25 s limit)
    t, out = terminal(["", "x", "r", "", *full_session_lines()[3:]])
    with StudyStore.open(db) as store:
        outcome = run_session(store, "P01", io=t, **fake_session_kwargs(scripts))
        assert outcome.end is SessionEnd.COMPLETED
        practice = [a for a in store.attempts("P01") if a.phase == "practice"]
        assert [(a.attempt, a.outcome) for a in practice] == [(1, "failure"), (2, "success")]
        assert practice[0].reason == "time limit (25 s)"
    assert "please type r, m, n, q or a" in out.getvalue()


def test_stop_and_resume_at_the_first_unfinished_step(tmp_path):
    db = make_store(tmp_path)
    lines = full_session_lines()
    first, rest = lines[:7], lines[7:]  # practice + treatment I and its questionnaire, then q
    t, out = terminal([*first, "q"])
    with StudyStore.open(db) as store:
        outcome = run_session(store, "P01", io=t, **fake_session_kwargs())
        assert outcome.end is SessionEnd.STOPPED and outcome.steps_done == 3
    assert "run the same command again to resume" in out.getvalue()
    t, out = terminal(rest)
    with StudyStore.open(db) as store:
        outcome = run_session(store, "P01", io=t, **fake_session_kwargs())
        assert outcome.end is SessionEnd.COMPLETED
        assert len(store.attempts("P01")) == 4 and len(store.answers("P01")) == 6
    assert "Resuming session P01: 3 of 8 steps done" in out.getvalue()


def test_accept_failure_after_the_last_attempt(tmp_path):
    db = make_store(tmp_path)
    scripts = {("practice/1", 1): NO_INPUT, ("practice/1", 2): NO_INPUT}
    t, out = terminal(["", "r", "", "m", *full_session_lines()[3:]])
    with StudyStore.open(db) as store:
        assert run_session(store, "P01", io=t, **fake_session_kwargs(scripts)).end is SessionEnd.COMPLETED
        practice = [a for a in store.attempts("P01") if a.phase == "practice"]
        assert [(a.outcome, a.reason) for a in practice] == [("failure", "time limit (25 s)")] * 2
        assert "failure_accepted" in [e.kind for e in store.events("P01")]
    assert "no attempts left" in out.getvalue()


def test_an_unplugged_controller_interrupts_the_attempt_and_run_resumes_it(tmp_path):
    db = make_store(tmp_path)
    scripts = {("practice/1", 1): "0.5, unplug\n"}
    t, out = terminal([""])
    with StudyStore.open(db) as store:
        assert run_session(store, "P01", io=t, **fake_session_kwargs(scripts)).end is SessionEnd.INTERRUPTED
        practice = [a for a in store.attempts("P01") if a.phase == "practice"]
        assert [(a.outcome, a.reason) for a in practice] == [("interrupted", "input device disconnected")]
        kinds = [e.kind for e in store.events("P01")]
        assert "disconnect" in kinds and "attempt_interrupted" in kinds and "failure_accepted" not in kinds
    assert "reconnect it, then run the same command to resume" in out.getvalue()
    t, out = terminal(full_session_lines()[2:])
    with StudyStore.open(db) as store:
        assert run_session(store, "P01", io=t, **fake_session_kwargs()).end is SessionEnd.COMPLETED
        practice = [a for a in store.attempts("P01") if a.phase == "practice"]
        assert [a.outcome for a in practice] == ["interrupted", "success"]


def test_abort_is_final(tmp_path):
    db = make_store(tmp_path)
    t, _ = terminal(["a", "yes"])
    with StudyStore.open(db) as store:
        assert run_session(store, "P01", io=t, **fake_session_kwargs()).end is SessionEnd.ABORTED
        t, _ = terminal([""])
        with pytest.raises(UserError, match="P01 was aborted"):
            run_session(store, "P01", io=t, **fake_session_kwargs())


def test_input_ending_mid_questionnaire_stores_nothing_of_it(tmp_path):
    db = make_store(tmp_path)
    t, _ = terminal(["", "s", "6"])  # practice, treatment I's attempt, then one answer and EOF
    with StudyStore.open(db) as store:
        with pytest.raises(UserError, match="input ended"):
            run_session(store, "P01", io=t, **fake_session_kwargs())
        assert store.answers("P01") == []
        assert len(store.completed_steps("P01")) == 2
        assert store.running("P01") is None  # the lock is released on the way out


def test_ctrl_c_in_an_attempt_keeps_it_interrupted_and_repeats_it(tmp_path):
    db = make_store(tmp_path)
    worlds: list = []
    kwargs = fake_session_kwargs(worlds=worlds)

    class Interrupting(InputDevice):
        def __init__(self, device):
            self.device = device

        def open(self):
            self.device.open()

        def close(self):
            self.device.close()

        def read(self, now=None):
            if now is not None and now >= 1.0:
                raise KeyboardInterrupt
            return self.device.read(now)

    inner = kwargs["device_factory"]
    kwargs["device_factory"] = lambda ctx: Interrupting(inner(ctx))
    t, _ = terminal([""])
    with StudyStore.open(db) as store:
        outcome = run_session(store, "P01", io=t, **kwargs)
        assert outcome.end is SessionEnd.INTERRUPTED
        (a,) = store.attempts("P01")
        assert a.outcome == "interrupted" and a.completion_time_s == pytest.approx(1.0)
        calls = worlds[0].calls
        assert calls[-2:] == ["stop", "stop"]  # stop at the interrupt, then close()
    t, _ = terminal(full_session_lines())
    with StudyStore.open(db) as store:
        assert run_session(store, "P01", io=t, **fake_session_kwargs()).end is SessionEnd.COMPLETED
        assert [x.outcome for x in store.attempts("P01")] == ["interrupted"] + ["success"] * 4


def test_each_task_and_its_scene_are_looked_up_once_and_carried_by_its_steps(tmp_path):
    db = make_store(tmp_path)
    t, _ = terminal(full_session_lines())
    kwargs = fake_session_kwargs()
    loaded: list[object] = []
    given: list[tuple[str, object]] = []

    def scene_loader(task):
        loaded.append(task)
        return reach_scene()

    policy_factory = kwargs["policy_factory"]

    def recording_policy_factory(protocol, treatment, scene):
        given.append((treatment, scene))
        return policy_factory(protocol, treatment, scene)

    kwargs.update(scene_loader=scene_loader, policy_factory=recording_policy_factory)
    with StudyStore.open(db) as store:
        protocol = store.protocol
        assert run_session(store, "P01", io=t, **kwargs).end is SessionEnd.COMPLETED
    # The practice and the task, each parsed once for all its attempts, from the protocol's own task objects.
    assert loaded == [protocol.practice[0], protocol.task("grasp")]
    practice_scene = given[0][1]
    assert given[0][0] == "teleop" and all(scene is not practice_scene for _, scene in given[1:])
    assert len({id(scene) for _, scene in given[1:]}) == 1
