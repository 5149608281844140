"""A session uses the protocol and scene texts hashed when it opened the study, never the files on disk later:
a scene file edited while the session waits at a prompt is not used."""

from __future__ import annotations

import shutil

import pytest

from study.protocol import load_protocol
from study.storage import StudyStore
from tests.study_run.cli_driver import Cli
from tests.study_run.helpers import DATA, fake_session_kwargs, terminal
from tests.study_run.test_run_e2e import db_rows

EDITED = "this is = not [valid TOML\n"


@pytest.fixture
def study(tmp_path):
    data = tmp_path / "data"
    shutil.copytree(DATA, data)
    db = tmp_path / "runshort.db"
    with StudyStore.create(db, load_protocol(data / "run-short.toml")) as store:
        store.enroll("P01")
    return db, data


@pytest.mark.slow
def test_a_scene_edited_while_the_real_command_waits_at_a_prompt_is_not_used(study):
    db, data = study
    cli = Cli("run", "P01", "--world", "sim", "--input", "scripted", "--script", str(data / "scripts"),
              "--db", str(db))
    cli.wait_for("Practice 1 of 1, attempt 1")
    (data / "scenes" / "grasp_one.toml").write_text(EDITED)  # the task's scene, read later by the old code
    cli.send("")
    cli.wait_for("attempt 1 of 2: Enter/s")  # the task's first attempt: its scene is the frozen one
    cli.send("s")
    cli.wait_for("question 1 of 2")
    cli.send("q")  # not an answer: stop here
    cli.kill()
    outcomes = db_rows(db, "SELECT block, outcome FROM attempts ORDER BY id")
    assert outcomes == [("practice", "success"), ("task", "success")], cli.output


def test_the_session_parses_every_scene_once_before_the_first_prompt(study):
    db, data = study
    events = []
    kwargs = fake_session_kwargs()
    make_device = kwargs["device_factory"]
    fake_scene = kwargs["scene_loader"]

    def device_factory(context):
        events.append("device")
        (data / "scenes" / "grasp_one.toml").write_text(EDITED)  # edited mid-session, before the next task
        return make_device(context)

    def scene_loader(task):
        events.append("scene")
        store.protocol.scene_for(task)  # the frozen text parses even after the file was edited
        return fake_scene(task)

    from study.session import AutoExperimenter, run_session

    io, _ = terminal(["4", "4", "y"] * 3 + ["I", "", "y"])
    with StudyStore.open(db) as store:
        kwargs.update(device_factory=device_factory, scene_loader=scene_loader)
        outcome = run_session(store, "P01", io=io, experimenter=AutoExperimenter(), **kwargs)
    assert outcome.end.value == "completed"
    assert events[:2] == ["scene", "scene"] and events.count("scene") == 2  # practice and task, up front


def test_a_stored_scene_that_no_longer_matches_its_hash_is_refused(study):
    import dataclasses

    from study.errors import ConfigError

    db, _ = study
    with StudyStore.open(db) as store:
        p = store.protocol
        scene = next(f for f in p.files if f.role == "scene")
        tampered = dataclasses.replace(p, files=tuple(
            dataclasses.replace(f, text=EDITED) if f is scene else f for f in p.files))
        with pytest.raises(ConfigError, match="as hashed"):
            tampered.scene_for(p.tasks[0])
