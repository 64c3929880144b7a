"""The control and physics cores do no I/O, read no clock and import no transport: checked
mechanically on the modules found on disk, transitively, and by ruff's banned-api rule."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
import tomllib
from fnmatch import fnmatch
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CORE_PACKAGES = ("agents", "plant")
CORE_MESSAGES = tuple(
    f"ringmpc.messages.{m}" for m in ("schemas", "links", "keys", "liveness", "names")
)


def is_adapter(name: str) -> bool:
    """Adapters are named so: a node (``node``, ``*_node``), an entry point (``__main__``),
    a file format (``*_file``) or the registry of installed controllers (``registry``: it
    reads the packages' metadata). Every other module of agents/ and plant/ is core."""
    leaf = name.rsplit(".", 1)[-1]
    return leaf in ("node", "__main__", "registry") or leaf.endswith(("_node", "_file"))


def core_modules() -> list[str]:
    """Found on disk, not listed by hand: a new module is core unless named as an adapter."""
    found = []
    for package in CORE_PACKAGES:
        for path in sorted((ROOT / package).glob("*.py")):
            name = f"ringmpc.{package}" + (f".{path.stem}" if path.stem != "__init__" else "")
            if not is_adapter(name):
                found.append(name)
    return found + list(CORE_MESSAGES)


def module_path(name: str) -> Path:
    path = ROOT / Path(*name.split(".")[1:])  # ringmpc.<folder>...: the folder's file
    return path / "__init__.py" if path.is_dir() else path.with_suffix(".py")


# Imported by no core module, directly or through another of ours. Third-party libraries may
# import some of them (scipy imports threading and subprocess): what counts is who imports.
FORBIDDEN = (
    "zenoh", "msgpack", "rerun", "socket", "subprocess", "threading", "asyncio",
    "multiprocessing", "time", "datetime", "os", "io", "pathlib", "importlib", "signal",
    "ringmpc.orchestrator", "ringmpc.messages.transport", "ringmpc.messages.codec",
    "ringmpc.messages.security",
)  # fmt: skip
NEVER_LOADED = ("zenoh", "msgpack", "rerun", "ringmpc.orchestrator")  # not even by a library
TRACER = """
import builtins, json, sys
OURS = ("ringmpc.agents", "ringmpc.plant", "ringmpc.messages")
FORBIDDEN = tuple(json.loads(sys.argv[1]))
found = []
real_import = builtins.__import__

def traced(name, globals=None, locals=None, fromlist=(), level=0):
    importer = (globals or {}).get("__name__", "")
    if level == 0 and ".".join(importer.split(".")[:2]) in OURS:
        wanted = [name] + [f"{name}.{f}" for f in fromlist or ()]
        for w in wanted:
            if any(w == f or w.startswith(f + ".") for f in FORBIDDEN):
                found.append(f"{importer} imports {w}")
    return real_import(name, globals, locals, fromlist, level)

builtins.__import__ = traced
for module in json.loads(sys.argv[2]):
    real_import(module)  # its own imports go through the tracer
loaded = [m for m in json.loads(sys.argv[3]) if m in sys.modules]
print(json.dumps({"found": found, "loaded": loaded}))
"""


def test_the_core_is_found_on_disk_and_includes_the_protocols():
    core = core_modules()
    assert {
        "ringmpc.agents.protocol",
        "ringmpc.agents.controllers",
        "ringmpc.agents.qp",
        "ringmpc.plant.world",
    } <= set(core)
    assert not {"ringmpc.agents.node", "ringmpc.plant.node", "ringmpc.plant.trace_file"} & set(core)


@pytest.mark.swarm
def test_importing_the_whole_core_imports_no_transport_clock_or_io_transitively():
    """A clean interpreter imports every core module through an import tracer: no module of
    ours that the core loads imports a forbidden module, and no transport is loaded at all."""
    args = [json.dumps(FORBIDDEN), json.dumps(core_modules()), json.dumps(NEVER_LOADED)]
    out = subprocess.run(
        [sys.executable, "-c", TRACER, *args], capture_output=True, text=True, check=True,
        cwd=ROOT,
    )  # fmt: skip
    report = json.loads(out.stdout)
    assert report == {"found": [], "loaded": []}, report


def test_core_modules_call_no_open_print_or_input():
    for name in core_modules():
        tree = ast.parse(module_path(name).read_text())
        names = {
            n.func.id
            for n in ast.walk(tree)
            if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)
        }
        assert not names & {"open", "print", "input", "__import__", "exec", "eval"}, name


def test_ruff_bans_file_and_process_io_in_the_core():
    """pyproject's banned-api (TID251) applies to the core files; adapters are exempt."""
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["ruff"]["lint"]
    banned = set(config["flake8-tidy-imports"]["banned-api"])
    assert {"numpy.save", "sys.stdout", "importlib", "subprocess", "zenoh"} <= banned
    exempt = config["per-file-ignores"]
    for name in core_modules():
        rel = str(module_path(name).relative_to(ROOT))
        assert not any(
            "TID251" in rules and fnmatch(rel, pattern) for pattern, rules in exempt.items()
        ), f"{rel} is exempt from the banned-api rule"


def test_the_agent_controller_never_receives_the_ring_size():
    """decide() takes own state, sensed neighbors and plans: nothing that counts the ring."""
    import inspect

    from ringmpc.agents.controllers import LocalController

    params = list(inspect.signature(LocalController.decide).parameters)
    assert params == ["self", "own_state", "sensed", "plans"]
    init = list(inspect.signature(LocalController.__init__).parameters)
    assert not {"satellites", "n_sats", "count"} & set(init)


def ruff(*args) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "ruff", "check", "--no-cache", "--select", "TID251", *args],
        capture_output=True, text=True, cwd=ROOT,
    )  # fmt: skip


@pytest.mark.swarm
def test_ruff_finds_no_banned_call_in_the_core():
    proc = ruff(*(str(module_path(name).relative_to(ROOT)) for name in core_modules()))
    assert proc.returncode == 0, proc.stdout


@pytest.mark.swarm
def test_ruff_catches_io_planted_in_core_code(tmp_path):
    planted = tmp_path / "planted.py"
    planted.write_text(
        "import importlib\nimport sys\n\nimport numpy as np\n\n\ndef f(x):\n"
        "    np.save('x.npy', x)\n    sys.stdout.write('hi')\n"
        "    importlib.import_module('zenoh')\n"
    )
    proc = ruff("--config", str(ROOT / "pyproject.toml"), str(planted))
    assert proc.returncode == 1
    for name in ("numpy.save", "sys.stdout", "importlib"):
        assert f"`{name}` is banned" in proc.stdout, proc.stdout
