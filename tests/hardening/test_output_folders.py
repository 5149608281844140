"""Export and analyze never delete a file they did not write, and a killed export leaves nothing half-written."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from study.outputs import MANIFEST


def _tree(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_export_over_an_earlier_export_holding_a_users_file_is_refused(run_cli, study_db, tmp_path):
    assert run_cli("export", "out", "--db", str(study_db))[0] == 0
    (tmp_path / "out" / "my_notes.txt").write_text("observations of P02")
    (tmp_path / "out" / "data" / "copy.db").write_bytes(study_db.read_bytes())  # the database copied in there
    before = _tree(tmp_path / "out")
    code, _, err = run_cli("export", "out", "--db", str(study_db))
    assert code == 2 and err.count("\n") == 1, err
    assert "which vosa-study did not write" in err and ("my_notes.txt" in err or "copy.db" in err)
    assert _tree(tmp_path / "out") == before  # nothing deleted, nothing replaced


def test_re_export_replaces_only_its_own_files(run_cli, study_db, tmp_path):
    assert run_cli("export", "out", "--db", str(study_db))[0] == 0
    manifest = json.loads((tmp_path / "out" / MANIFEST).read_text())
    assert manifest["tool"] == "export" and "codebook.csv" in manifest["files"]
    (tmp_path / "out" / "codebook.csv").write_text("stale")
    assert run_cli("export", "out", "--db", str(study_db))[0] == 0
    assert (tmp_path / "out" / "codebook.csv").read_text().startswith("table,column")
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out")]  # no temporary folder left


def test_a_folder_without_a_manifest_is_refused_even_if_it_looks_like_an_export(run_cli, study_db, tmp_path):
    folder = tmp_path / "old"
    folder.mkdir()
    (folder / "dataset_description.json").write_text("{}")  # an export of an older version, or a lookalike
    (folder / "thesis.tex").write_text("keep")
    code, _, err = run_cli("export", "old", "--db", str(study_db))
    assert code == 2 and "no .vosa-study-files.json" in err
    assert sorted(p.name for p in folder.iterdir()) == ["dataset_description.json", "thesis.tex"]


def test_analyze_refuses_a_folder_holding_a_users_file(run_cli, tidy_csv, tmp_path):
    assert run_cli("analyze", str(tidy_csv), "--out", "res")[0] == 0
    assert json.loads((tmp_path / "res" / MANIFEST).read_text())["tool"] == "analysis"
    (tmp_path / "res" / "my_notes.txt").write_text("mine")
    before = _tree(tmp_path / "res")
    code, _, err = run_cli("analyze", str(tidy_csv), "--out", "res")
    assert code == 2 and "my_notes.txt" in err and err.count("\n") == 1
    assert _tree(tmp_path / "res") == before


def test_analyze_into_an_export_folder_is_refused(run_cli, study_db, tidy_csv, tmp_path):
    assert run_cli("export", "exp", "--db", str(study_db))[0] == 0
    code, _, err = run_cli("analyze", str(tidy_csv), "--out", "exp")
    assert code == 2 and "'export' output" in err


def test_a_failed_analysis_leaves_no_folder(run_cli, tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("participant,task,treatment,measure\nP01,grasp,vosa,trust\n")  # no value column
    code, _, _ = run_cli("analyze", str(bad), "--out", "res")
    assert code == 2
    assert not (tmp_path / "res").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".res")]


def test_a_killed_export_leaves_the_old_export_and_its_temporaries_are_cleaned(study_db, tmp_path):
    from study.export import export_study

    out = tmp_path / "out"
    export_study(study_db, out)
    before = _tree(out)
    # A real export killed (SIGKILL) while it writes: its codebook step blocks until the test kills it.
    script = (
        "import sys, time, pathlib, study.export as e\n"
        "def slow(*args):\n"
        "    pathlib.Path(sys.argv[3]).write_text('building')\n"
        "    time.sleep(60)\n"
        "e._write_codebook = slow\n"
        "e.export_study(sys.argv[1], sys.argv[2])\n"
    )
    flag = tmp_path / "flag"
    proc = subprocess.Popen([sys.executable, "-c", script, str(study_db), str(out), str(flag)])
    deadline = time.monotonic() + 60
    while not flag.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert flag.exists()
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert _tree(out) == before  # the old export, whole
    assert (tmp_path / f".out.tmp-{proc.pid}").is_dir()  # what the killed run left
    export_study(study_db, out)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out")]  # cleaned by the next run


def test_an_old_output_moved_aside_by_a_killed_run_is_put_back(study_db, tmp_path):
    from study.export import export_study

    out = export_study(study_db, tmp_path / "out")
    before = _tree(out)
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    moved = tmp_path / f".out.old-{int(dead.stdout)}"
    os.rename(out, moved)  # killed between moving the old export aside and renaming the new one in
    export_study(study_db, out)
    assert not moved.exists()
    assert set(_tree(out)) == set(before)


def test_an_earlier_output_is_replaced_file_by_its_manifest_and_nested_outputs_are_kept(tmp_path):
    from study.outputs import claim, publish

    def build(names):
        def write(tmp):
            for name in names:
                (tmp / name).write_text(name)
        return write

    publish(claim(tmp_path / "res", "analysis", "--out"), build(["a.md", "b.png"]))
    publish(claim(tmp_path / "res" / "export", "export", "export"), build(["codebook.csv"]))  # the pilot's layout
    written = publish(claim(tmp_path / "res", "analysis", "--out"), build(["a.md"]))
    assert [p.name for p in written] == ["a.md"]
    assert sorted(_tree(tmp_path / "res")) == [MANIFEST, "a.md", f"export/{MANIFEST}", "export/codebook.csv"]


def test_init_cleans_what_a_killed_init_left_and_nothing_else(run_cli, proto_dir, tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    data = tmp_path / "data"
    data.mkdir()
    left = [data / f".vosapaper.db.{int(dead.stdout)}.tmp", data / f".vosapaper.db.{int(dead.stdout)}.tmp-wal"]
    for path in left:
        path.write_bytes(b"half-built")
    (data / "notes.tmp").write_text("mine")
    assert run_cli("init", "protocols/paper.toml")[0] == 0
    assert sorted(p.name for p in data.iterdir()) == ["notes.tmp", "vosapaper.db"]
