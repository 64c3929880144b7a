"""docs/ARCHITECTURE.md stays a map of what exists: at most 150 lines, every path it names
is there, and every module of the four packages is named in it."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MAP = ROOT / "docs" / "ARCHITECTURE.md"
PACKAGES = ("agents", "plant", "messages", "orchestrator")


def test_the_map_is_short():
    assert len(MAP.read_text().splitlines()) <= 150


def test_every_path_the_map_names_exists():
    text = MAP.read_text()
    named = set(
        re.findall(r"`((?:agents|plant|messages|orchestrator|docs|tests|scenarios)/[\w/.]*)`", text)
    )
    missing = sorted(p for p in named if not (ROOT / p.rstrip("/")).exists())
    assert named and missing == []


def test_every_module_is_on_the_map():
    text = MAP.read_text()
    modules = [
        p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")
        if p.name not in ("__init__.py", "__main__.py")
    ]  # fmt: skip
    missing = sorted(str(p.relative_to(ROOT)) for p in modules if f"`{p.name}`" not in text
                     and f"{p.parent.name}/{p.name}" not in text)  # fmt: skip
    assert missing == []
    for sub in (ROOT / "orchestrator").glob("*/__init__.py"):
        assert f"orchestrator/{sub.parent.name}/" in text, sub.parent.name
