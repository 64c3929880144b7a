"""Drift is loud: the installed packages are the ones requirements.lock pins, and
pyproject.toml's ranges admit them.

tools/relock tests a candidate lock by pointing RINGMPC_LOCK at it. To run the tests against
unlocked versions on purpose, set RINGMPC_LOCK_CHECK=off.
"""

from __future__ import annotations

import os
import tomllib
from importlib import metadata
from pathlib import Path

import pytest
from packaging.markers import Marker
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parents[1]
LOCK = Path(os.environ.get("RINGMPC_LOCK", ROOT / "requirements.lock"))  # tools/relock: a new one
FAST_MOVING = ("rerun-sdk", "eclipse-zenoh", "clarabel")  # an upper bound below the next minor


def locked() -> dict[str, str]:
    """name -> version for every pin of the lock whose marker holds here."""
    pins = {}
    for line in LOCK.read_text().splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        spec, _, marker = line.partition(";")
        if marker.strip() and not Marker(marker.strip()).evaluate():
            continue
        name, _, version = spec.strip().partition("==")
        assert version, f"requirements.lock: {line!r} is not an exact pin"
        pins[canonicalize_name(name)] = version.strip()
    return pins


def project() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def direct_requirements() -> list[Requirement]:
    p = project()
    extras = [r for reqs in p["optional-dependencies"].values() for r in reqs]
    return [Requirement(r) for r in [*p["dependencies"], *extras]]


@pytest.mark.skipif(
    os.environ.get("RINGMPC_LOCK_CHECK") == "off", reason="RINGMPC_LOCK_CHECK=off: on purpose"
)
def test_every_installed_package_is_the_locked_version():
    drift = []
    for name, version in sorted(locked().items()):
        try:
            have = metadata.version(name)
        except metadata.PackageNotFoundError:
            drift.append(f"{name}: locked {version}, not installed")
            continue
        if have != version:
            drift.append(f"{name}: locked {version}, installed {have}")
    assert not drift, "installed packages differ from requirements.lock:\n" + "\n".join(drift)


def test_the_lock_pins_every_direct_dependency_inside_its_range():
    pins = locked()
    for req in direct_requirements():
        name = canonicalize_name(req.name)
        assert name in pins, f"{req.name} is not in requirements.lock"
        assert req.specifier.contains(pins[name], prereleases=True), (
            f"{req.name}: locked {pins[name]} is outside pyproject's range {req.specifier}"
        )


def test_fast_moving_dependencies_have_a_lower_and_an_upper_bound():
    ranges = {canonicalize_name(r.name): r.specifier for r in direct_requirements()}
    for name in FAST_MOVING:
        operators = {s.operator for s in ranges[name]}
        assert ">=" in operators and "<" in operators, f"{name}: {ranges[name]} is open"
    for name, spec in ranges.items():
        assert any(s.operator == ">=" for s in spec), f"{name}: no tested lower bound"
