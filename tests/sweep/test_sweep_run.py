"""A 2 x 2 sweep end to end (2 simulated participants a cell, the test protocol) on a Dask LocalCluster, and
killed (SIGKILL of the real command) then resumed: the same sweep.csv; a cell of it on one worker and on the
process pool: the same rows. Each cell is a sound pilot database that the analysis reads, with the verdicts
the analysis gives."""

from __future__ import annotations

import csv
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from analysis.pipeline import run_analysis
from study.pilot import check_pilot_database, pilot_population
from study.storage import StudyStore
from study.sweeps.runner import SweepSummary, cell_folder, run_sweep

pytest.importorskip("distributed")

REPO = Path(__file__).resolve().parents[2]
SWEEP = Path(__file__).parent / "protocols" / "two_by_two.toml"
HYPOTHESES = ("H1", "H2", "H3", "H4", "H5")

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, SweepSummary]:
    out = tmp_path_factory.mktemp("dask2")
    return out, run_sweep(SWEEP, out, workers=2)


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def _db(out: Path, summary: SweepSummary, index: int) -> Path:
    return cell_folder(out, summary.cells[index]) / "pilot.db"


def test_a_two_by_two_sweep_runs_every_cell_as_a_pilot_on_a_local_cluster(
    uninterrupted: tuple[Path, SweepSummary], tmp_path: Path
) -> None:
    out, summary = uninterrupted
    assert len(summary.cells) == 4 and summary.participants_run == 8
    rows = _rows(out / "sweep.csv")
    assert list(rows[0])[:9] == ["cell", "population.skill_mean", "assistance.alpha_max", "task", "treatment",
                                 "measure", "mean", "sd", "n"]
    assert {r["cell"] for r in rows} == {c.id for c in summary.cells}
    assert {r["treatment"] for r in rows} == {"teleop", "sag", "vosa"}
    assert {"time_s", "input_magnitude", "helpfulness"} <= {r["measure"] for r in rows}
    for index, cell in enumerate(summary.cells):
        db = _db(out, summary, index)
        assert check_pilot_database(db) == []  # two workers wrote each cell's database at once
        with StudyStore.open(db, verify=False) as store:
            assert pilot_population(store) == cell.population
            assert len(store.participants()) == 2
        # The verdicts and descriptives are the analysis's own, on the cell's database.
        _, results, hypotheses = run_analysis(db, tmp_path / cell.id)
        mine = [r for r in rows if r["cell"] == cell.id]
        for h in hypotheses:
            assert {r[f"{h.code}_verdict"] for r in mine} == {h.verdict}
        entry = results.entry("pick_and_place", "time_s")
        vosa = next(t for t in entry.record["treatments"] if t["treatment"] == "vosa")
        row = next(r for r in mine if r["measure"] == "time_s" and r["treatment"] == "vosa")
        assert float(row["mean"]) == pytest.approx(vosa["mean"]) and int(row["n"]) == 2
        assert (cell_folder(out, cell) / "analysis" / "report.md").is_file()
    # The factor values are what each cell ran: a low-skill population has lower drawn skills.
    assert {(r["population.skill_mean"], r["assistance.alpha_max"]) for r in rows} == {
        ("0.4", "0.5"), ("0.4", "0.8"), ("0.8", "0.5"), ("0.8", "0.8")}
    for h in HYPOTHESES:
        assert (out / f"heatmap_{h}.png").stat().st_size > 0 and (out / f"heatmap_{h}.pdf").is_file()
    summary_md = (out / "sweep.md").read_text()
    assert "These data are simulated" in summary_md and all(f"## {h}" in summary_md for h in HYPOTHESES)
    claims = _rows(out / "sweep_claims.csv")
    assert {c["hypothesis"] for c in claims} == set(HYPOTHESES)


def test_a_cell_database_is_a_study_database_that_analyze_reads(
    uninterrupted: tuple[Path, SweepSummary], tmp_path: Path
) -> None:
    out, summary = uninterrupted
    proc = subprocess.run([sys.executable, "-m", "study", "analyze", str(_db(out, summary, 0)), "--out",
                           str(tmp_path / "report")], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "These data are simulated" in (tmp_path / "report" / "report.md").read_text()


def test_running_a_finished_sweep_again_recomputes_nothing(uninterrupted: tuple[Path, SweepSummary]) -> None:
    out, summary = uninterrupted
    before = (out / "sweep.csv").read_text()
    cached = {c.id: (cell_folder(out, c) / "aggregate.json").stat().st_mtime_ns for c in summary.cells}
    reports = {c.id: (cell_folder(out, c) / "analysis" / "report.md").stat().st_mtime_ns for c in summary.cells}
    again = run_sweep(SWEEP, out, workers=2)
    assert again.participants_run == 0
    assert {c.id: (cell_folder(out, c) / "aggregate.json").stat().st_mtime_ns for c in summary.cells} == cached
    assert {c.id: (cell_folder(out, c) / "analysis" / "report.md").stat().st_mtime_ns
            for c in summary.cells} == reports
    assert (out / "sweep.csv").read_text() == before


def _one_cell(tmp_path: Path, skill_mean: float, alpha_max: float) -> Path:
    """A sweep of one cell of the 2 x 2 grid: the same inputs, hence the same cell (id and all)."""
    path = tmp_path / "one_cell.toml"
    path.write_text(f'protocol = "{SWEEP.parent / "tiny.toml"}"\nparticipants = 2\nseed = 3\n[factors]\n'
                    f'"population.skill_mean" = [{skill_mean}]\n"assistance.alpha_max" = [{alpha_max}]\n')
    return path


def _cell_rows(path: Path, cell_id: str) -> list[dict[str, str]]:
    return [r for r in _rows(path) if r["cell"] == cell_id]


def test_the_same_seed_gives_the_same_results_on_one_worker(
    uninterrupted: tuple[Path, SweepSummary], tmp_path: Path
) -> None:
    out, _ = uninterrupted
    summary = run_sweep(_one_cell(tmp_path, 0.8, 0.5), tmp_path / "out", workers=1)
    (cell,) = summary.cells
    assert summary.participants_run == 2
    assert _rows(tmp_path / "out" / "sweep.csv") == _cell_rows(out / "sweep.csv", cell.id) != []


def test_the_local_process_pool_gives_the_same_results(
    uninterrupted: tuple[Path, SweepSummary], tmp_path: Path
) -> None:
    out, _ = uninterrupted
    summary = run_sweep(_one_cell(tmp_path, 0.4, 0.8), tmp_path / "out", workers=2, local_pool=True)
    (cell,) = summary.cells
    assert summary.participants_run == 2
    assert check_pilot_database(cell_folder(tmp_path / "out", cell) / "pilot.db") == []
    assert _rows(tmp_path / "out" / "sweep.csv") == _cell_rows(out / "sweep.csv", cell.id) != []


def _count(dbs: list[Path], sql: str) -> int:
    total = 0
    for db in dbs:
        if not db.exists():
            continue
        try:
            conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5)
            try:
                total += conn.execute(sql).fetchone()[0]
            finally:
                conn.close()
        except sqlite3.OperationalError:
            pass  # not created yet
    return total


def test_a_sweep_killed_mid_run_and_resumed_gives_the_same_sweep_csv(
    uninterrupted: tuple[Path, SweepSummary], tmp_path: Path
) -> None:
    out, summary = uninterrupted
    dbs = [cell_folder(tmp_path, c) / "pilot.db" for c in summary.cells]
    cmd = [sys.executable, "-m", "study", "sweep", str(SWEEP), "--out", str(tmp_path), "--workers", "2"]
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 240
        # Wait for a participant to have finished and attempts to be in flight: the kill lands mid-session.
        while time.monotonic() < deadline and proc.poll() is None and not (
            _count(dbs, "SELECT count(*) FROM steps WHERE step_key = 'task/pick_and_place/preference'") >= 1
            and _count(dbs, "SELECT count(*) FROM attempts WHERE outcome IS NULL") >= 1
        ):
            time.sleep(0.1)
        assert proc.poll() is None, "the sweep finished before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)  # the command itself; its Dask workers end with it
        proc.wait(timeout=30)
        gone_by = time.monotonic() + 15
        while _group_alive(proc.pid) and time.monotonic() < gone_by:
            time.sleep(0.2)
        assert not _group_alive(proc.pid), "the LocalCluster's workers outlived the killed command"
    finally:
        os.killpg(proc.pid, signal.SIGKILL) if _group_alive(proc.pid) else None
    finished_before = _count(dbs, "SELECT count(*) FROM steps WHERE step_key = 'task/pick_and_place/preference'")
    assert 1 <= finished_before < 8
    # What the kill cut off, read after it: an attempt seen in flight before the kill may have ended in the
    # instant between (a run on CI once saw none left).
    cut_off = _count(dbs, "SELECT count(*) FROM attempts WHERE outcome IS NULL")
    resumed = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=600)
    assert resumed.returncode == 0, resumed.stderr
    assert (tmp_path / "sweep.csv").read_text() == (out / "sweep.csv").read_text()
    # Every attempt the kill cut off is kept as interrupted (and replayed), and nothing is duplicated.
    assert _count(dbs, "SELECT count(*) FROM attempts WHERE outcome = 'interrupted'") == cut_off
    assert all(check_pilot_database(db) == [] for db in dbs)


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True
