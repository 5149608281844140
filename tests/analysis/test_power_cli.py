"""``vosa-study power`` through the real command line: the files it writes, a rerun into its own folder, and
every refusal (one line, exit code 2, nothing written)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from analysis.power import COLUMNS
from analysis.power_report import POWER_FILES
from analysis.synthetic import generate_study
from study.outputs import MANIFEST

pytestmark = pytest.mark.slow  # each call starts the CLI (pandas, pingouin): seconds on a shared machine

REPO = Path(__file__).resolve().parents[2]
Written = tuple[Path, subprocess.CompletedProcess[str]]


def power(*args: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "study", "power", *map(str, args)], cwd=REPO, capture_output=True,
                          text=True, timeout=300)


@pytest.fixture(scope="module")
def study_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("source") / "measures.csv"
    generate_study(18, seed=4)[0].to_csv(path, index=False)
    return path


@pytest.fixture(scope="module")
def written(study_csv: Path, tmp_path_factory: pytest.TempPathFactory) -> Written:
    out = tmp_path_factory.mktemp("out") / "power"
    proc = power(study_csv, "--n", "6,10", "--reps", "100", "--seed", "7", "--protocol",
                 REPO / "protocols" / "paper.toml", "--out", out)
    assert proc.returncode == 0, proc.stderr
    return out, proc


def test_every_file_is_written_with_the_documented_shape(written: Written) -> None:
    out, proc = written
    assert sorted(p.name for p in out.iterdir()) == sorted([*POWER_FILES, MANIFEST])  # nothing else, no temporary file
    table = pd.read_csv(out / "power.csv")
    assert tuple(table.columns) == COLUMNS
    assert set(table["hypothesis"]) == {"H1", "H2", "H3", "H4", "H5"}
    assert set(table["method"]) == {"resampling", "analytic", "analytic bound"}
    assert set(table["n"]) == {6, 12}  # 10 rounded up to two blocks of the paper's Williams design
    assert table["power"].between(0, 1).all()
    settings = json.loads((out / "power.json").read_text())
    assert settings["n_asked"] == [6, 10] and settings["n_grid"] == [6, 12] and settings["reps"] == 100
    assert settings["seed"] == 7 and settings["design_block"] == 6 and settings["margin_pct"] == 20.0
    assert settings["alpha"] == 0.05 and len(settings["source_sha256"]) == 64 and settings["simulated"] == "all"
    assert settings["versions"]["pingouin"] == "0.7.0"
    md = (out / "power.md").read_text()
    assert "These data are simulated" in md and "say nothing about the effects in people" in md
    assert "10 -> 12" in md  # the rounding is said
    assert "N for 80 %" in md and "cannot say" in md
    assert (out / "power.png").read_bytes().startswith(b"\x89PNG")
    assert (out / "power.pdf").read_bytes().startswith(b"%PDF")
    assert "rounded up to whole blocks of 6: 10 -> 12" in proc.stdout
    assert "H1:" in proc.stdout and "say nothing about people" in proc.stdout


def test_a_rerun_replaces_its_own_outputs(written: Written, study_csv: Path) -> None:
    out, _ = written
    before = (out / "power.csv").read_text()
    proc = power(study_csv, "--n", "6,10", "--reps", "100", "--seed", "7", "--protocol",
                 REPO / "protocols" / "paper.toml", "--out", out)
    assert proc.returncode == 0, proc.stderr
    assert (out / "power.csv").read_text() == before  # the same seed: the same powers
    assert sorted(p.name for p in out.iterdir()) == sorted([*POWER_FILES, MANIFEST])
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]  # no temporary folder left


@pytest.fixture(scope="module")
def database(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real study database of 14 simulated participants, allocated by the paper's Williams design at
    enrollment (the Likert items the hypotheses read only, to keep it quick)."""
    import numpy as np

    from study.protocol import load_protocol
    from study.storage import StudyStore

    path = tmp_path_factory.mktemp("db") / "vosapaper.db"
    store = StudyStore.create(path, load_protocol(REPO / "protocols" / "paper.toml"))
    rng = np.random.default_rng(0)
    try:
        for i in range(14):
            code = f"P{i + 1:02d}"
            store.enroll(code, simulated=True)
            for task in ("pick_and_place", "deceptive_grasping", "shelving"):
                for treatment, mean in (("teleop", 90.0), ("sag", 70.0), ("vosa", 60.0)):
                    ok = store.begin_attempt(code, task, treatment, started_at=2.0)
                    store.finish_attempt(ok, "success", "", {
                        "completion_time_s": mean + float(rng.normal(0, 15)),
                        "input_magnitude": 3 * mean + float(rng.normal(0, 40)), "input_integral_s": mean / 3})
                    for item in ("recognition", "helpfulness"):
                        store.save_answer(code, task, treatment, item, int(rng.integers(1, 8)))
    finally:
        store.close()
    return path


def test_a_database_is_resampled_balanced_over_its_stored_design(database: Path, tmp_path: Path) -> None:
    out = tmp_path / "power"
    proc = power(database, "--n", "6,12", "--reps", "100", "--out", out)
    assert proc.returncode == 0, proc.stderr
    settings = json.loads((out / "power.json").read_text())
    assert settings["balanced"] is True and settings["design_block"] == 6 and settings["participants"] == 14
    assert settings["protocol"] == "paper.toml" and "williams design, 6 sequences" in settings["design"]
    assert any("from each of the 6 sequences" in note for note in settings["sampling_notes"])
    assert settings["untestable"] == {}
    table = pd.read_csv(out / "power.csv")
    assert set(table["hypothesis"]) == {"H1", "H2", "H3", "H4", "H5"}


def _refused(proc: subprocess.CompletedProcess[str], words: str) -> None:
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and words in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize(("args", "words"), [
    (("--n", "4,12", "--protocol", REPO / "protocols" / "paper.toml"), "N = 4 is below one block of the design"),
    (("--n", "2"), "N = 2 is below 3 participants"),
    (("--n", "6,10001"), "N = 10001 is above 10,000"),
    (("--reps", "99"), "--reps 99: expected at least 100"),
    (("--n", "6:x"), "--n '6:x': expected START:STOP:STEP"),
    (("--n", "60:6:6"), "--n '60:6:6': expected START:STOP:STEP"),
    (("--margin", "0"), "--margin: expected a percentage"),
])
def test_bad_settings_are_refused_in_one_line(study_csv: Path, tmp_path: Path, args: tuple[object, ...],
                                              words: str) -> None:
    out = tmp_path / "power"
    _refused(power(study_csv, "--out", out, *args), words)
    assert not out.exists()


def test_a_source_without_the_hypotheses_tasks_is_refused(tmp_path: Path) -> None:
    measures = generate_study(6, seed=1)[0]
    measures["task"] = measures["task"].map({"pick_and_place": "stacking", "deceptive_grasping": "pouring",
                                             "shelving": "wiping"})
    source = tmp_path / "other.csv"
    measures.to_csv(source, index=False)
    out = tmp_path / "power"
    _refused(power(source, "--out", out, "--reps", "100"), "none of H1-H5 can be tested")
    assert not out.exists()


def test_a_folder_with_someone_elses_files_is_refused_and_left_alone(study_csv: Path, tmp_path: Path) -> None:
    out = tmp_path / "results"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    _refused(power(study_csv, "--out", out, "--reps", "100"), "not empty and holds no earlier vosa-study power")
    assert [p.name for p in out.iterdir()] == ["notes.txt"]


def test_a_missing_source_is_refused(tmp_path: Path) -> None:
    _refused(power(tmp_path / "nope.db", "--out", tmp_path / "power"), "no such file or directory")


def test_power_never_imports_the_simulator_and_its_command_loads_light() -> None:
    code = (
        "import sys, typer, study.commands.power as c; c.register(typer.Typer()); "
        "heavy = [m for m in ('pandas', 'pingouin', 'matplotlib') if m in sys.modules]; "
        "import analysis.power, analysis.power_report, analysis.vectorised, analysis.resampling; "
        "bad = [m for m in ('pybullet', 'study.worlds') if m in sys.modules]; "
        "print(heavy, bad); sys.exit(bool(heavy or bad))"
    )
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
