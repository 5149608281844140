"""Re-answering a pilot offline (study.calibration.reanswer): a pilot run with a response model of its own
(not the hand-set one) is re-answered from its stored features; with the model that made them the answers and
preferences come back exactly, with another model or seed they change, deterministically, and the re-answered
tables carry them in place of the stored ones while time and input stay; the stored robot_share is the robot's
share of the trajectory's ticks, and a pilot stored without it is answered as it was."""

from __future__ import annotations

import dataclasses
import json
import shutil
import sqlite3
from pathlib import Path

import pytest

from study.calibration.reanswer import reanswer, with_answers
from study.calibration.responses import read_answers
from study.calibration.statistics import PilotTables
from study.errors import UserError
from study.pilot import ANSWER_EVENT, EXPERIENCE_EVENT, pilot_responses, prepare_pilot, run_participant, stored_features
from study.responses import HAND_SET_RESPONSES, Features, ItemResponse, ResponseModel
from study.simulated.experience import ASSISTED_ALPHA
from study.storage import StudyStore

pytestmark = pytest.mark.slow

TINY = Path(__file__).parents[1] / "sweep" / "protocols"
FRUSTRATION = """
[questionnaire.items.frustration]
text = "How frustrating was this task for you?"
anchors = ["Not at all frustrating", "Extremely frustrating"]
better = "lower"
"""


def _own_model() -> ResponseModel:
    items = dict(HAND_SET_RESPONSES.items)
    items["frustration"] = ItemResponse({"fight": 2.0, "stick_effort": 1.5}, {}, (3.9, 4.3, 4.7, 5.1, 5.6, 6.3))
    items["helpfulness"] = ItemResponse({"right_goal_help": 3.5, "robot_alone": 2.0}, {},
                                        (1.2, 2.0, 2.9, 3.8, 4.6, 5.2))
    return dataclasses.replace(HAND_SET_RESPONSES, items=items, bias_sd=0.8, noise_sd=0.9)


@pytest.fixture(scope="module")
def pilot(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("reanswer")
    shutil.copytree(TINY / "scenes", folder / "scenes")
    protocol = folder / "tiny.toml"
    text = (TINY / "tiny.toml").read_text()
    protocol.write_text(text.replace("\n[preference]", FRUSTRATION + "\n[preference]"))
    db = folder / "pilot.db"
    for code in prepare_pilot(db, protocol, 3, seed=4, responses=_own_model()):
        assert run_participant(str(db), code, 4)[1] == "completed"
    return db


def _stored(db: Path) -> tuple[dict, dict]:
    with StudyStore.open(db, verify=False) as store:
        answers: dict = {}
        for a in store.answers():
            answers.setdefault((a.participant, a.task, a.treatment), {})[a.item] = a.value
        return answers, {(p.participant, p.task): p.treatment for p in store.preferences()}


def test_the_model_that_made_the_answers_gives_them_back(pilot: Path) -> None:
    with StudyStore.open(pilot, verify=False) as store:
        assert pilot_responses(store) == _own_model()
    answers, preferences = _stored(pilot)
    again = reanswer(pilot, _own_model())
    assert len(answers) == 9 and {k: dict(v) for k, v in again.answers.items()} == answers
    assert dict(again.preferences) == preferences and again.seed == 4


def test_another_model_or_seed_answers_otherwise_and_the_same_seed_alike(pilot: Path) -> None:
    answers, _ = _stored(pilot)
    hand_set = reanswer(pilot, HAND_SET_RESPONSES)
    assert {k: dict(v) for k, v in hand_set.answers.items()} != answers  # the pilot answered with its own model
    other = reanswer(pilot, _own_model(), seed=11)
    assert other == reanswer(pilot, _own_model(), seed=11)
    assert {k: dict(v) for k, v in other.answers.items()} != answers


def test_the_reanswered_tables_replace_answers_and_preferences_only(pilot: Path) -> None:
    tables = PilotTables.from_database(pilot)
    same = with_answers(tables, reanswer(pilot, _own_model()), ("helpfulness", "frustration"))
    assert same.measures.equals(tables.measures)
    other = with_answers(tables, reanswer(pilot, HAND_SET_RESPONSES, seed=2), ("helpfulness", "frustration"))
    likert = tables.measures["measure"].isin(tables.likert)
    assert other.measures[~likert].equals(tables.measures[~likert])
    assert not other.measures[likert]["value"].equals(tables.measures[likert]["value"])
    assert set(other.preferences["participant"]) == {"P01", "P02", "P03"}
    with pytest.raises(UserError, match="not the same pilot"):
        with_answers(tables, reanswer(pilot, _own_model()), ("helpfulness",))


def test_a_file_that_is_not_a_pilot_is_refused(tmp_path: Path) -> None:
    with pytest.raises(UserError, match="no such pilot database"):
        reanswer(tmp_path / "none.db", HAND_SET_RESPONSES)


def _strip_robot_share(db: Path, drop_experiences: bool = False) -> None:
    """Make ``db`` a pilot stored before robot_share existed (and, with ``drop_experiences``, one without the
    operator's experiences to derive it from)."""
    conn = sqlite3.connect(db)
    try:
        conn.execute("UPDATE events SET payload = json_remove(payload, '$.features.robot_share') WHERE kind = ?",
                     (ANSWER_EVENT,))
        if drop_experiences:
            conn.execute("DELETE FROM events WHERE kind = ?", (EXPERIENCE_EVENT,))
        conn.commit()
    finally:
        conn.close()


def test_the_stored_robot_share_is_the_robots_share_of_the_trajectory(pilot: Path) -> None:
    # Per answered treatment: the finished task attempts' trajectory rows are its ticks, and the operator counts
    # a tick assisted when it sees that tick's alpha > ASSISTED_ALPHA at the next tick (the last tick's is never
    # seen); their ratio is the stored robot_share, and the share derived from the stored experiences.
    conn = sqlite3.connect(f"file:{pilot}?mode=ro", uri=True)
    try:
        events = [json.loads(p) for (p,) in conn.execute("SELECT payload FROM events WHERE kind = ?", (ANSWER_EVENT,))]
        codes = [c for (c,) in conn.execute("SELECT code FROM events WHERE kind = ?", (ANSWER_EVENT,))]
        shares = []
        for code, event in zip(codes, events, strict=True):
            _, task, treatment, _ = event["step"].split("/")
            ticks = assisted = 0
            for (attempt_id,) in conn.execute(
                    "SELECT id FROM attempts WHERE code = ? AND block = 'task' AND task = ? AND treatment = ? "
                    "AND outcome IS NOT NULL AND outcome != 'interrupted'", (code, task, treatment)):
                alphas = [a for (a,) in conn.execute("SELECT alpha FROM trajectory WHERE attempt_id = ? ORDER BY seq",
                                                     (attempt_id,))]
                ticks += len(alphas)
                assisted += sum(a > ASSISTED_ALPHA for a in alphas[:-1])
            assert event["features"]["robot_share"] == assisted / ticks, (code, task, treatment)
            shares.append(assisted / ticks)
    finally:
        conn.close()
    with StudyStore.open(pilot, verify=False) as store:
        for code, event in zip(codes, events, strict=True):
            _, task, treatment, _ = event["step"].split("/")
            stored = {k: v for k, v in event["features"].items() if k != "robot_share"}
            assert stored_features(store, code, task, treatment, stored) == Features(**event["features"])
    assert len(shares) == 9 and 0.0 in shares and max(shares) > 0.2  # teleop's none, the assisted ones' some


def test_a_pilot_stored_without_robot_share_is_answered_as_it_was(pilot: Path, tmp_path: Path) -> None:
    old = tmp_path / "old.db"
    shutil.copy(pilot, old)
    _strip_robot_share(old)
    assert reanswer(old, _own_model()) == reanswer(pilot, _own_model())
    assert read_answers([old]) == read_answers([pilot])
    _strip_robot_share(old, drop_experiences=True)
    with pytest.raises(UserError) as caught:
        reanswer(old, _own_model())
    assert "the stored answers have no robot_share and the pilot stored 0 operator experiences for 1 finished " \
           "attempts to derive it from" in str(caught.value) and "\n" not in str(caught.value)
