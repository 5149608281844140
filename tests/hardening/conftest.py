"""Fixtures for the hardening tests: a small filled study database (built once, copied per test), a tidy CSV
the analysis accepts, and the in-process CLI of ``tests/study_data``."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from tests.study_data.conftest import edit_protocol, proto_dir, run_cli  # noqa: F401 - fixtures shared with the data tests

REPO = Path(__file__).resolve().parents[2]


def fill_study(db: Path, protocol: Path, participants: int = 4, samples: int = 200) -> None:
    """A study at ``db`` with ``participants`` enrolled, each with one finished attempt (a trajectory of
    ``samples`` samples) and the first treatment's questionnaire answered."""
    from study.protocol import load_protocol
    from study.storage import StudyStore

    with StudyStore.create(db, load_protocol(protocol)) as store:
        for _ in range(participants):
            p = store.enroll(None)
            task = store.protocol.task_names[0]
            treatment = p.allocation[task][0]
            attempt = store.begin_attempt(p.code, task, treatment)
            with store.trajectory_writer(attempt) as writer:
                for k in range(samples):
                    writer.append({"time": 0.1 * k, "ee_position": [0.4, 0.1, 0.2], "u_h": [0.0, 0.0, 1.0],
                                   "alpha": 0.3, "phase": "grasping"})
            store.finish_attempt(attempt, "success", "", {"completion_time_s": 20.0, "input_magnitude": 50.0})
            for item in store.protocol.questionnaire.item_ids:
                store.save_answer(p.code, task, treatment, item, 4)
            store.log_event(p.code, "note", {"text": "fixture"})


@pytest.fixture(scope="session")
def template_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A filled pilot-short study, built once per test session; copy it, never write to it."""
    root = tmp_path_factory.mktemp("template")
    shutil.copytree(REPO / "protocols", root / "protocols")
    db = root / "study.db"
    fill_study(db, root / "protocols" / "pilot-short.toml")
    return db


@pytest.fixture
def study_db(template_db: Path, proto_dir: Path, tmp_path: Path) -> Path:  # noqa: F811
    """A copy of the template study at tmp/data/pilotshort.db (the protocol copied beside it in tmp/protocols)."""
    target = tmp_path / "data" / "pilotshort.db"
    target.parent.mkdir(exist_ok=True)
    shutil.copy(template_db, target)
    return target


@pytest.fixture(scope="session")
def tidy_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A generated study's tidy measures CSV (the analysis's simplest source)."""
    from analysis.synthetic import generate_study

    path = tmp_path_factory.mktemp("tidy") / "study.csv"
    measures, _ = generate_study(18, 5)  # 18: below 14 scipy's Wilcoxon runs a slow permutation test
    path.write_text(measures.to_csv(index=False, lineterminator="\n"))
    return path
