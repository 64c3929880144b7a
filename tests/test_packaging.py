"""What `pip install` puts into site-packages: ringmpc and its dist-info, nothing else (the
repository's top-level folders are mapped under ringmpc by pyproject.toml), and every module of
the four folders is in it. A real wheel, built by pip with the locked setuptools."""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = ("agents", "plant", "messages", "orchestrator")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """Built from a copy of the checkout: setuptools builds in the source tree (build/)."""
    work = tmp_path_factory.mktemp("wheel")
    junk = (".git", ".venv", "build", "dist", "runs", "*.egg-info", "__pycache__", ".*_cache")
    src = shutil.copytree(ROOT, work / "src", symlinks=True, ignore=shutil.ignore_patterns(*junk))
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
         "-w", str(work), str(src)],
        check=True, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    (found,) = work.glob("ringmpc-*.whl")
    return found


@pytest.mark.swarm  # pip builds the wheel in a process of its own
def test_the_wheel_installs_ringmpc_and_its_dist_info_only(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    top = {name.split("/")[0] for name in names}
    assert top == {"ringmpc", next(t for t in top if t.endswith(".dist-info"))}, top
    entry = next(n for n in names if n.endswith("entry_points.txt"))
    assert (
        "ringmpc = ringmpc.orchestrator.cli.entry:main"
        in zipfile.ZipFile(wheel).read(entry).decode()
    )


@pytest.mark.swarm
def test_the_wheel_holds_every_module_of_the_four_folders(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    modules = {
        f"ringmpc/{p.relative_to(ROOT).as_posix()}"
        for d in FOLDERS
        for p in (ROOT / d).rglob("*.py")
    }
    assert modules <= names, sorted(modules - names)
    assert "ringmpc/__init__.py" in names and "ringmpc/__main__.py" in names
    assert not any(name.startswith("ringmpc/ringmpc/") for name in names)
