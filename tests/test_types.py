"""The type check: mypy, configured in pyproject.toml's [tool.mypy] (agents/, plant/,
messages/ and orchestrator/scenario/), reports no error. Run in this process (mypy.api), so
the fast lane's no-process guard holds; a planted type error shows the check can fail."""

from __future__ import annotations

from pathlib import Path

import pytest

api = pytest.importorskip("mypy.api", reason="mypy is not installed (the test extras have it)")

ROOT = Path(__file__).resolve().parents[1]
CONFIG = str(ROOT / "pyproject.toml")


def test_the_checked_packages_have_no_type_error(monkeypatch):
    monkeypatch.chdir(ROOT)  # [tool.mypy] files are relative to the repository's root
    out, err, status = api.run(["--config-file", CONFIG])
    assert status == 0, f"mypy found type errors (status {status}):\n{out}{err}"
    assert "Success: no issues found" in out, out


def test_a_planted_type_error_is_reported(monkeypatch, tmp_path):
    planted = tmp_path / "planted.py"
    planted.write_text("def half(x: int) -> int:\n    return x / 2\n")
    monkeypatch.chdir(ROOT)
    # the project's settings, on this one file; its cache kept out of the repository's
    out, err, status = api.run(
        ["--config-file", CONFIG, "--cache-dir", str(tmp_path / "cache"), str(planted)]
    )
    assert status == 1, f"mypy missed the planted error (status {status}):\n{out}{err}"
    assert "planted.py:2: error: Incompatible return value type" in out, out
