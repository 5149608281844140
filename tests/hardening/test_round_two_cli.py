"""Issue 24, items 2, 5, 7, 9 and 11: the sweep folder under the rule of every output folder, Dask addresses
checked and bounded, counts bounded before anything is written, files that would block refused, seeds >= 0
everywhere, and the unclear messages made clear. Through the real CLI (in-process; a subprocess where a hang
must be bounded)."""

from __future__ import annotations

import os
import socket
import sqlite3
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.hardening.conftest import REPO
from tests.hardening.support import one_line, vosa

TINY = REPO / "tests" / "sweep" / "protocols" / "tiny.toml"


def _sweep(tmp_path: Path, body: str = "", participants: int = 1) -> Path:
    path = tmp_path / "grid.toml"
    path.write_text(f'protocol = "{TINY}"\nparticipants = {participants}\nseed = 1\n{body}', encoding="utf-8")
    return path


# -- item 2: the sweep's folder ---------------------------------------------------------------------------------


def test_sweep_refuses_a_folder_with_the_labs_own_files(run_cli, tmp_path):
    lab = tmp_path / "lab"
    lab.mkdir()
    mine = {name: f"the lab's own {name}\n" for name in ("sweep.toml", "sweep.md", "sweep.csv", "sweep_claims.csv")}
    for name, text in mine.items():
        (lab / name).write_text(text)
    code, _, err = run_cli("sweep", str(_sweep(tmp_path)), "--out", str(lab))
    assert code == 2
    assert "not empty and holds no earlier vosa-study sweep" in one_line(err)
    assert {p.name: p.read_text() for p in lab.iterdir()} == mine


@pytest.mark.parametrize("out", ["", "."])
def test_sweep_refuses_the_current_folder(run_cli, tmp_path, out):
    (tmp_path / "notes.txt").write_text("mine")
    code, _, err = run_cli("sweep", str(_sweep(tmp_path)), "--out", out)
    assert code == 2 and "expected the name of an output folder" in one_line(err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["grid.toml", "notes.txt"]


def test_a_second_sweep_into_a_running_sweeps_folder_is_refused(run_cli, tmp_path):
    import fcntl

    from study.sweeps.runner import LOCK_FILE, claim_sweep_folder

    out = tmp_path / "out"
    claim_sweep_folder(out)
    with open(out / LOCK_FILE, "w") as held:  # the first sweep, still running (its own open of the lock)
        fcntl.flock(held, fcntl.LOCK_EX)
        code, _, err = run_cli("sweep", str(_sweep(tmp_path)), "--out", str(out))
    assert code == 2 and "another sweep is running into this folder" in one_line(err)
    assert not (out / "cells").exists()


def test_the_estimate_is_given_before_anything_is_written(tmp_path):
    from study.sweeps.runner import plan_checked
    from study.sweeps.spec import load_sweep

    out = tmp_path / "out"
    seen = []
    spec = load_sweep(_sweep(tmp_path, '[factors]\n"assistance.alpha_max" = [0.5, 0.8]\n', participants=3))
    plan_checked(spec, out, lambda text: seen.append((text, out.exists())))
    assert seen == [("2 cell(s) x 3 participant(s) = 6 session(s), about 0.01 GB of data", False)]


# -- item 9: counts --------------------------------------------------------------------------------------------


def test_a_billion_participants_is_refused_naming_the_sweep_files_key(run_cli, tmp_path):
    code, _, err = run_cli("sweep", str(_sweep(tmp_path, participants=1_000_000_000)), "--out", "out")
    assert code == 2
    line = one_line(err)
    assert "grid.toml: participants: expected an integer >= 1 and <= 10000" in line and "--participants" not in line
    assert not (tmp_path / "out").exists()


def test_ten_thousand_cells_are_refused_at_once(run_cli, tmp_path):
    values = ", ".join(f"{0.3 + i / 1000:.3f}" for i in range(100))
    body = f'[factors]\n"population.skill_mean" = [{values}]\n"assistance.alpha_max" = [{values}]\n'
    started = time.perf_counter()
    code, _, err = run_cli("sweep", str(_sweep(tmp_path, body)), "--out", "out")
    assert code == 2 and "at most 1000 cells" in one_line(err) and "10,000 cells" in err
    assert time.perf_counter() - started < 10
    assert not (tmp_path / "out").exists()


def test_power_refuses_an_unbounded_number_of_resamples(run_cli, tidy_csv):
    code, _, err = run_cli("power", str(tidy_csv), "--out", "pw", "--reps", "99999999999999999999")
    assert code == 2 and "--reps 99999999999999999999: expected at most 100,000" in one_line(err)


def test_power_refuses_a_grid_of_billions_before_building_it(run_cli, tidy_csv):
    code, _, err = run_cli("power", str(tidy_csv), "--out", "pw", "--n", "6:99999999999:1")
    assert code == 2 and "above 10,000" in one_line(err)


# -- item 5: options that raised ---------------------------------------------------------------------------------


def test_the_same_treatment_as_its_own_reference_is_refused(run_cli, tidy_csv):
    code, _, err = run_cli("analyze", str(tidy_csv), "--out", "A", "--treatment", "teleop", "--reference", "Teleop")
    assert code == 2 and "expected a treatment other than --treatment teleop" in one_line(err)


@pytest.mark.parametrize("command", [["power", "x.csv", "--out", "q"], ["snapshot"], ["pilot", "--participants", "1"],
                                     ["demo"]])
def test_a_negative_seed_is_refused_by_every_command(run_cli, command):
    code, _, err = run_cli(*command, "--seed", "-1")
    assert code == 2
    assert "--seed" in err and "greater than or equal to 0" in err and "Traceback" not in err


class _Server:
    """A TCP server on localhost that is not a Dask scheduler: it sends ``greeting`` (or nothing) to each client."""

    def __init__(self, greeting: bytes | None) -> None:
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.greeting = greeting
        self.clients: list[socket.socket] = []
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        while True:
            try:
                client, _ = self.sock.accept()
            except OSError:
                return
            self.clients.append(client)
            if self.greeting is not None:
                client.sendall(self.greeting)

    def close(self) -> None:
        for c in self.clients:
            c.close()
        self.sock.close()


@pytest.fixture
def server(request: pytest.FixtureRequest) -> Iterator[_Server]:
    s = _Server(request.param)
    yield s
    s.close()


@pytest.mark.parametrize("address, expected", [
    ("garbage", "'garbage': not an address"),
    ("inproc://x", "inproc:// is not a scheduler a sweep can reach"),
    ("tcp://127.0.0.1:99999", "not an address"),
])
def test_a_scheduler_address_that_is_not_one_is_refused_before_any_file(run_cli, tmp_path, address, expected):
    code, _, err = run_cli("sweep", str(_sweep(tmp_path)), "--out", "out", "--scheduler", address)
    assert code == 2 and expected in one_line(err)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("server, expected", [
    (b"SSH-2.0-OpenSSH_9.6\r\n", "speaks another protocol"),
    (None, "sends no Dask handshake within 1 s (a web server, or the dashboard's port?)"),
], indirect=["server"])
def test_a_server_that_is_not_dask_is_refused_within_the_probe_time(run_cli, tmp_path, monkeypatch, server, expected):
    monkeypatch.setattr("study.sweeps.backends.PROBE_TIMEOUT_S", 1.0)
    started = time.perf_counter()
    code, _, err = run_cli("sweep", str(_sweep(tmp_path)), "--out", "out", "--scheduler",
                           f"tcp://127.0.0.1:{server.port}")
    assert code == 2 and expected in one_line(err)
    assert time.perf_counter() - started < 10
    assert not (tmp_path / "out").exists()


# -- item 7: files that would block --------------------------------------------------------------------------------


@pytest.mark.parametrize("what", ["analyze", "power", "analyze --protocol", "run --script"])
def test_a_fifo_is_refused_wherever_a_file_is_read(tmp_path, tidy_csv, study_db, what):
    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    args = {"analyze": ["analyze", str(fifo), "--out", "A"],
            "power": ["power", str(fifo), "--out", "P"],
            "analyze --protocol": ["analyze", str(tidy_csv), "--out", "A", "--protocol", str(fifo)],
            "run --script": ["run", "P01", "--input", "scripted", "--script", str(fifo), "--db", str(study_db)]}[what]
    proc = vosa(args, tmp_path, "</dev/null", timeout=60)
    assert proc.returncode == 2
    assert "a named pipe (FIFO), which would block" in one_line(proc.stderr)


# -- item 11: clear messages ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("command", [["enroll"], ["run", "P01", "--input", "scripted", "--script", "scripts"]])
def test_a_moved_protocol_is_not_answered_with_an_option_the_command_lacks(run_cli, proto_dir, tmp_path, command):
    import shutil

    shutil.copytree(REPO / "tests" / "study_run" / "data" / "scripts", tmp_path / "scripts")
    assert run_cli("init", str(proto_dir / "pilot-short.toml"), "--db", "s.db")[0] == 0
    assert run_cli("enroll", "P01", "--db", "s.db")[0] == 0
    proto_dir.rename(tmp_path / "elsewhere")
    code, _, err = run_cli(*command, "--db", "s.db")
    assert code == 2
    line = one_line(err)
    assert "is missing: restore it" in line and "--protocol" not in line


def test_the_analysis_of_a_study_without_finished_participants_names_the_database(run_cli, proto_dir, tmp_path):
    assert run_cli("init", str(proto_dir / "pilot-short.toml"), "--db", "s.db")[0] == 0
    assert run_cli("enroll", "--db", "s.db")[0] == 0
    code, _, err = run_cli("analyze", "s.db", "--out", "A")
    assert code == 2
    line = one_line(err)
    assert "s.db" in line and "vosa-analysis-" not in line and "/tmp" not in line


def test_a_read_only_failure_of_init_names_the_database_not_its_build_file(run_cli, proto_dir, tmp_path, monkeypatch):
    def read_only() -> str:
        raise sqlite3.OperationalError("attempt to write a readonly database")

    monkeypatch.setattr("study.storage.store.now_iso", read_only)
    code, _, err = run_cli("init", str(proto_dir / "pilot-short.toml"), "--db", "x.db")
    assert code == 2
    line = one_line(err)
    assert "x.db: the file or its folder is read-only" in line and ".tmp" not in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["protocols"]


def test_alpha_bounds_in_the_wrong_order_name_both_values(run_cli, edit_protocol):
    protocol = edit_protocol("pilot-short.toml", "alpha_low = 0.4", "alpha_low = 0.8")
    code, _, err = run_cli("init", str(protocol), "--db", "s.db")
    assert code == 2 and "expected alpha_high > alpha_low, got 'alpha_low = 0.8, alpha_high = 0.7'" in one_line(err)
    protocol = edit_protocol("pilot-short.toml", "alpha_high = 0.7\n", "", out="default_high.toml")
    protocol.write_text(protocol.read_text().replace("alpha_low = 0.4", "alpha_low = 0.8"))
    code, _, err = run_cli("init", str(protocol), "--db", "s.db")
    assert code == 2 and "assistance.alpha_low: expected alpha_high > alpha_low, got 'alpha_low = 0.8, " \
        "alpha_high = 0.7 (the default)'" in one_line(err)


def test_an_anova_that_cannot_be_computed_says_why(run_cli, tidy_csv, tmp_path):
    text = tidy_csv.read_text().splitlines()
    rows = [text[0]] + [line if ",pick_and_place," not in line or ",time_s," not in line else
                        ",".join([*line.split(",")[:4], "50.0", *line.split(",")[5:]]) for line in text[1:]]
    constant = tmp_path / "constant.csv"
    constant.write_text("\n".join(rows) + "\n")
    code, _, err = run_cli("analyze", str(constant), "--out", "A")
    assert code == 0, err
    report = (tmp_path / "A" / "report.md").read_text()
    assert "could not be computed (its p is undefined: the values do not vary" in report
    assert "computed ()" not in report


def test_another_tools_folder_is_named_with_the_right_article(run_cli, study_db, tidy_csv):
    assert run_cli("export", "exp", "--db", str(study_db))[0] == 0
    code, _, err = run_cli("power", str(tidy_csv), "--out", "exp")
    assert code == 2 and "holds a vosa-study 'export' output, not a power;" in one_line(err)


def test_values_too_large_to_analyse_are_refused_without_numpy_warnings(tidy_csv, tmp_path):
    text = tidy_csv.read_text().splitlines()
    rows = [text[0]] + [",".join([*line.split(",")[:4], "1e308", *line.split(",")[5:]]) if ",time_s," in line
                        else line for line in text[1:]]
    huge = tmp_path / "huge.csv"
    huge.write_text("\n".join(rows) + "\n")
    proc = vosa(["analyze", str(huge), "--out", "A"], tmp_path)
    assert proc.returncode == 2
    assert "expected a value below 1e+12, got 1e+308" in one_line(proc.stderr)
