"""A pilot's world settings (``study.worlds.sim_settings``) are part of the pilot: ``--world-settings`` (or the
environment's ``VOSA_SIM_SETTINGS``) chooses them when the pilot starts, the pilot stores their name, every worker
builds its world from the stored name whatever its own environment says (a Dask worker on another machine), and a
resume in other settings is refused in one line, as one with another seed or population is."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path
from typing import Any

import pytest

from study.pilot import pilot_world_settings, prepare_pilot, run_participant
from study.storage import StudyStore
from study.worlds.sim_settings import FAST, FULL, SETTINGS_ENV
from tests.support.tiny_pilot import TINY, pilot_event, run_tiny_pilot


def _stored_world(db: Path) -> Any:
    return pilot_event(db).get("world_settings")


def _drop_stored(db: Path, *keys: str) -> None:
    """Make the pilot in ``db`` look started by older code, which stored none of ``keys``."""
    conn = sqlite3.connect(db)
    with conn:
        (payload,) = conn.execute("SELECT payload FROM events WHERE kind = 'pilot_started'").fetchone()
        old = {k: v for k, v in json.loads(payload).items() if k not in keys}
        conn.execute("UPDATE events SET payload = ? WHERE kind = 'pilot_started'", (json.dumps(old),))
    conn.close()


def test_every_worker_builds_the_world_the_pilot_stored_not_the_one_its_environment_names(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    db = tmp_path / "p.db"
    (code,) = prepare_pilot(db, TINY, 1, seed=0, world=FAST)
    assert _stored_world(db) == "fast"
    monkeypatch.setenv(SETTINGS_ENV, "full")  # this worker's own environment says otherwise
    import study.worlds.from_protocol as from_protocol

    built: list[Any] = []
    real = from_protocol.simulated_world

    def spy(protocol: Any, **kwargs: Any) -> Any:
        built.append(kwargs.get("settings"))
        return real(protocol, **kwargs)

    monkeypatch.setattr(from_protocol, "simulated_world", spy)
    _, end, done, total = run_participant(str(db), code, 0)
    assert (end, done) == ("completed", total)
    assert built and all(settings is FAST for settings in built)


def test_a_pilot_started_before_world_settings_were_stored_runs_in_the_default(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    db = tmp_path / "p.db"
    prepare_pilot(db, TINY, 1, seed=0)
    _drop_stored(db, "world_settings", "world_values")
    monkeypatch.delenv(SETTINGS_ENV, raising=False)
    with StudyStore.open(db) as store:
        assert pilot_world_settings(store) is FULL
    monkeypatch.setenv(SETTINGS_ENV, "fast")
    with StudyStore.open(db) as store:
        assert pilot_world_settings(store) is FAST
    prepare_pilot(db, TINY, 1, seed=0)  # nothing stored to disagree with: it goes on


def test_a_pilot_is_resumed_only_in_the_values_its_preset_had_when_it_started(tmp_path: Path) -> None:
    from dataclasses import replace

    from study.errors import UserError
    from study.worlds.sim_settings import settings_values

    db = tmp_path / "p.db"
    prepare_pilot(db, TINY, 1, seed=0, world=FAST)
    assert pilot_event(db)["world_values"] == settings_values(FAST)
    prepare_pilot(db, TINY, 1, seed=0, world=FAST)  # the same values: it goes on
    # FAST as another version of the code has it: the attempts would change world mid-way.
    other = replace(FAST, contact_margin_m=0.01, wrist_shadows=True)
    with pytest.raises(UserError, match=r"p\.db: this pilot was started in the 'fast' world settings as they were "
                                        r"then \(contact_margin_m: 0\.002 -> 0\.01; wrist_shadows: False -> True\); "
                                        r"its attempts would change world mid-way: pass another --db"):
        prepare_pilot(db, TINY, 1, seed=0, world=other)
    # A FAST pilot from before the values were stored cannot be told apart from an older FAST's: refused.
    _drop_stored(db, "world_values")
    with pytest.raises(UserError, match="as they were then \\(the values were not stored then\\)"):
        prepare_pilot(db, TINY, 1, seed=0, world=FAST)
    # FULL does not change: a FULL pilot from before goes on.
    full = tmp_path / "full.db"
    prepare_pilot(full, TINY, 1, seed=0, world=FULL)
    _drop_stored(full, "world_values")
    prepare_pilot(full, TINY, 1, seed=0, world=FULL)


@pytest.mark.slow
def test_the_command_stores_its_settings_and_refuses_a_resume_in_others(tmp_path: Path) -> None:
    first = run_tiny_pilot(tmp_path, "--world-settings", "fast")
    assert first.returncode == 0, first.stderr
    assert "world settings fast" in first.stderr
    assert _stored_world(tmp_path / "p.db") == "fast"
    for args, env in ((("--world-settings", "full"), None), ((), {SETTINGS_ENV: "full"}), ((), None)):
        again = run_tiny_pilot(tmp_path, *args, env=env)
        assert again.returncode == 2, again.stderr
        lines = [line for line in again.stderr.splitlines() if line.strip()]
        assert len(lines) == 1, again.stderr
        assert lines[0].endswith("p.db: this pilot was started in the 'fast' world settings, not 'full'; run it "
                                 "again with --world-settings fast to continue, or pass another --db for a new "
                                 "pilot")
    same = run_tiny_pilot(tmp_path, env={SETTINGS_ENV: "fast"})  # the same settings by the environment: it goes on
    assert same.returncode == 0, same.stderr


def test_an_unknown_preset_is_one_line_and_nothing_written(tmp_path: Path) -> None:
    result = run_tiny_pilot(tmp_path, "--world-settings", "quick")
    assert result.returncode == 2, result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].endswith("--world-settings: no preset 'quick'; expected one of fast, full")
    assert not (tmp_path / "p.db").exists() and not (tmp_path / "out").exists()
