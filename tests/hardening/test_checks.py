"""`make test` (what `.ci/run` runs) lints and type-checks before the suite, so a type error fails CI."""

from __future__ import annotations

import shutil
import subprocess
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.skipif(shutil.which("make") is None, reason="needs make")
def test_make_test_runs_ruff_then_mypy_then_pytest() -> None:
    # -n prints the recipe without running it (nor the install, were the virtual environment stale).
    proc = subprocess.run(["make", "-n", "test"], cwd=REPO, capture_output=True, text=True, timeout=60, check=True)
    lines = proc.stdout.splitlines()
    order = [next(i for i, line in enumerate(lines) if key in line) for key in ("ruff check", "bin/mypy", "pytest")]
    assert order == sorted(order), proc.stdout
    assert "make test" in (REPO / ".ci" / "run").read_text(encoding="utf-8")


def test_mypy_checks_the_three_packages_and_vosa_strictly() -> None:
    config = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["mypy"]
    assert set(config["packages"]) == {"study", "vosa", "analysis"}
    assert config["strict"] is True
    assert any(o["module"] == "vosa.*" and o.get("strict") for o in config["overrides"])
    # Only libraries without stubs may be let off their missing imports, never the project's own modules.
    unchecked = [m for o in config["overrides"] if o.get("ignore_missing_imports") for m in o["module"]]
    assert unchecked and not any(m.split(".")[0] in {"study", "vosa", "analysis"} for m in unchecked)
