"""``vosa-study pilot --population FILE`` through the real command: the pilot runs and stores the file's
population, path, SHA-256 and response table; the hand-set file is the default pilot byte for byte; a bad file is
one line and exit code 2 with nothing written; a resumed pilot with another population or response model is
refused in one line, one with the same people from another file continues."""

from __future__ import annotations

import hashlib
import subprocess
from pathlib import Path

import pytest

from tests.support.tiny_pilot import pilot_event, run_tiny_pilot

REPO = Path(__file__).resolve().parents[2]
HAND_SET = REPO / "protocols" / "populations" / "hand-set.toml"
LOW_SKILL = '[source]\nkind = "hand-set"\ndoc = "a test"\n\n[population]\nskill_mean = 0.3\ntrust_mean = 0.5\n'
RESPONSES = "\n[responses]\nnoise_sd = 0.8\n"


def _one_line(result: subprocess.CompletedProcess[str]) -> str:
    assert result.returncode == 2, result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    return lines[0]


@pytest.mark.parametrize(("name", "text", "expected"), [
    ("nope.toml", None, "nope.toml: (file): expected an existing population TOML file, got 'no such file'"),
    ("folder", None, "folder: (file): expected an existing population TOML file, got 'not a file'"),
    ("broken.toml", "[population\n", "broken.toml: (file): expected valid TOML"),
    ("typo.toml", LOW_SKILL + "skil_mean = 0.4\n", "typo.toml: population.skil_mean: expected one of"),
    ("type.toml", LOW_SKILL.replace("0.3", '"low"'), "type.toml: population.skill_mean: expected a number > 0"),
    ("table.toml", LOW_SKILL + "[respones]\n", "table.toml: respones: expected no such key"),
])
def test_a_bad_population_file_is_one_line_exit_2_and_nothing_written(tmp_path: Path, name: str,
                                                                      text: str | None, expected: str) -> None:
    if name == "folder":
        (tmp_path / name).mkdir()
    elif text is not None:
        (tmp_path / name).write_text(text)
    before = sorted(tmp_path.iterdir())
    assert expected in _one_line(run_tiny_pilot(tmp_path, "--population", name))
    assert sorted(tmp_path.iterdir()) == before


@pytest.mark.slow
def test_the_hand_set_file_is_the_default_pilot_byte_for_byte(tmp_path: Path) -> None:
    for folder, extra in (("default", ()), ("hand-set", ("--population", str(HAND_SET)))):
        (tmp_path / folder).mkdir()
        result = run_tiny_pilot(tmp_path / folder, *extra)
        assert result.returncode == 0, result.stderr
    default, hand_set = (tmp_path / f / "out" / "results.json" for f in ("default", "hand-set"))
    assert default.read_bytes() == hand_set.read_bytes()
    assert "population_file" not in pilot_event(tmp_path / "default" / "p.db")
    assert pilot_event(tmp_path / "hand-set" / "p.db")["population_file"]["sha256"] == hashlib.sha256(
        HAND_SET.read_bytes()).hexdigest()


@pytest.mark.slow
def test_a_pilot_runs_its_file_and_a_resume_with_other_people_is_refused(tmp_path: Path) -> None:
    low = tmp_path / "low.toml"
    low.write_text(LOW_SKILL + RESPONSES)
    first = run_tiny_pilot(tmp_path, "--population", "low.toml")
    assert first.returncode == 0, first.stderr
    assert "1 simulated participant(s) of population low.toml" in first.stderr
    event = pilot_event(tmp_path / "p.db")
    assert event["population"]["skill_mean"] == 0.3 and event["population"]["trust_mean"] == 0.5
    assert event["population"]["noise_median_deg"] == 10.0  # the defaults under the file's values
    assert event["population_file"] == {"path": "low.toml", "sha256": hashlib.sha256(low.read_bytes()).hexdigest(),
                                        "source": {"kind": "hand-set", "doc": "a test"}}
    assert event["responses"]["noise_sd"] == 0.8  # the whole model the table gives, as the pilot answers with it
    assert (tmp_path / "out" / "results.json").is_file()

    line = _one_line(run_tiny_pilot(tmp_path, "--population", str(HAND_SET)))
    assert line.endswith("p.db: this pilot was started with another operator population (from low.toml) "
                         "(trust_mean: 0.5 -> 0.666667; skill_mean: 0.3 -> 0.625); pass another database for a "
                         "new pilot")
    assert "another operator population (from low.toml)" in _one_line(run_tiny_pilot(tmp_path))
    (tmp_path / "no-responses.toml").write_text(LOW_SKILL)
    assert "another response model (from low.toml)" in _one_line(run_tiny_pilot(tmp_path, "--population",
                                                                          "no-responses.toml"))
    # The same people from another file (a comment added): continued, the first file stays recorded.
    (tmp_path / "same.toml").write_text("# the same people\n" + LOW_SKILL + RESPONSES)
    again = run_tiny_pilot(tmp_path, "--population", "same.toml", "--out", "again")
    assert again.returncode == 0, again.stderr
    assert pilot_event(tmp_path / "p.db") == event
    assert (tmp_path / "again" / "results.json").read_bytes() == (tmp_path / "out" / "results.json").read_bytes()
