"""The layout shows the architecture: one subpackage per concern in orchestrator/, no import
cycles anywhere (function-level imports included), and every package is installed."""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("agents", "plant", "messages", "orchestrator")
CONCERNS = {"cli", "sim", "swarm", "viewer", "experiments", "scenario"}
# orchestrator's layers, top to bottom: a module imports its own layer's and those below only
LAYERS = ("cli", "experiments", "swarm", "viewer", "sim", "scenario")


def module_name(path: Path) -> str:
    """The installed name of a module of the four top-level folders (ringmpc.<folder>...)."""
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(("ringmpc", *(parts[:-1] if parts[-1] == "__init__" else parts)))


def our_modules() -> dict[str, Path]:
    return {module_name(p): p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}


def imports_of(path: Path, known: set[str]) -> set[str]:
    """Our modules that ``path`` imports anywhere in its body (``from a import b`` counts as
    a.b when that is a module, else as a)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [f"{node.module}.{a.name}" for a in node.names] + [node.module]
        else:
            continue
        for name in names:
            if name in known:
                found.add(name)
    return found


def import_graph() -> dict[str, set[str]]:
    modules = our_modules()
    known = set(modules)
    return {name: imports_of(path, known) - {name} for name, path in modules.items()}


def modules_named_in_strings(path: Path, known: set[str]) -> set[str]:
    """Our modules that ``path`` names in a string, as a process will import them: the
    module after ``"-m"`` in a command line's list, and in orchestrator/swarm/launcher.py
    every name in its module-level lists (what the fork server preloads, the cold nodes)."""
    tree = ast.parse(path.read_text())
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.List | ast.Tuple):
            items = node.elts
            for before, item in zip(items, items[1:], strict=False):
                if isinstance(before, ast.Constant) and before.value == "-m":
                    found.add(getattr(item, "value", None))
    if path == ROOT / "orchestrator" / "swarm" / "launcher.py":
        for stmt in tree.body:
            if isinstance(stmt, ast.Assign | ast.AnnAssign) and stmt.value is not None:
                for node in ast.walk(stmt.value):
                    if isinstance(node, ast.Constant):
                        found.add(node.value)
    return {name for name in found if name in known}


def layer_graph() -> dict[str, set[str]]:
    """The import graph plus the modules named in strings (modules_named_in_strings)."""
    modules = our_modules()
    known = set(modules)
    graph = import_graph()
    for name, path in modules.items():
        graph[name] |= modules_named_in_strings(path, known) - {name}
    return graph


def layer_of(module: str) -> int | None:
    """The index in LAYERS of a ringmpc.orchestrator.<layer> module; None for any other."""
    parts = module.split(".")
    if len(parts) > 2 and parts[:2] == ["ringmpc", "orchestrator"] and parts[2] in LAYERS:
        return LAYERS.index(parts[2])
    return None


def upward_edges(graph: dict[str, set[str]]) -> list[str]:
    """Every edge from a layer's module to a module of a layer above it."""
    return [
        f"{module} imports {target}"
        for module, targets in sorted(graph.items())
        if (here := layer_of(module)) is not None
        for target in sorted(targets)
        if (there := layer_of(target)) is not None and there < here
    ]


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            # a package's __init__ is imported with its modules; skip that edge
            if nxt == node.rsplit(".", 1)[0]:
                continue
            if state.get(nxt) == 1:
                return path[path.index(nxt) :] + [nxt]
            if nxt not in state and (cycle := visit(nxt)):
                return cycle
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (cycle := visit(node)):
            return cycle
    return None


def test_there_is_no_import_cycle():
    cycle = find_cycle(import_graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_the_cycle_finder_finds_a_planted_cycle():
    graph = {"a.x": {"a.y"}, "a.y": {"a.z"}, "a.z": {"a.x"}, "a.w": set()}
    assert find_cycle(graph) == ["a.x", "a.y", "a.z", "a.x"]
    assert find_cycle({"a.x": {"a.y"}, "a.y": set()}) is None


def test_no_layer_of_the_orchestrator_imports_one_above_it():
    bad = upward_edges(layer_graph())
    assert bad == [], f"upward imports (layers top to bottom: {', '.join(LAYERS)}): {bad}"


def test_the_layer_check_finds_a_planted_upward_import(tmp_path):
    graph = {
        "ringmpc.orchestrator.sim.x": {
            "ringmpc.orchestrator.cli.y",
            "ringmpc.orchestrator.scenario.z",
            "ringmpc.plant.w",
        },
        "ringmpc.orchestrator.cli.y": {"ringmpc.orchestrator.sim.x", "ringmpc.orchestrator.cli.v"},
        # not a layer's (the purity test's concern)
        "ringmpc.agents.u": {"ringmpc.orchestrator.cli.y"},
    }
    assert upward_edges(graph) == ["ringmpc.orchestrator.sim.x imports ringmpc.orchestrator.cli.y"]
    planted = tmp_path / "planted.py"
    planted.write_text(
        'CMD = ["-m", "ringmpc.orchestrator.cli.y", "-m"]\nname = "ringmpc.orchestrator.sim.x"\n'
    )
    known = {"ringmpc.orchestrator.cli.y", "ringmpc.orchestrator.sim.x"}
    assert modules_named_in_strings(planted, known) == {"ringmpc.orchestrator.cli.y"}
    preloads = modules_named_in_strings(ROOT / "orchestrator" / "swarm" / "launcher.py", known)
    assert preloads == set()  # what it names is the nodes' and its own layer's
    graph = layer_graph()
    viewer = "ringmpc.orchestrator.viewer.node"
    assert viewer in graph["ringmpc.orchestrator.swarm.launcher"]  # COLD_MODULES
    assert viewer in graph["ringmpc.orchestrator.swarm.nodes"]  # ["-m", ...]


def test_the_old_cli_cycle_is_gone():
    graph = import_graph()
    assert "ringmpc.orchestrator.cli.main" not in graph["ringmpc.orchestrator.cli.sweep"]


def test_orchestrator_is_one_subpackage_per_concern():
    top = ROOT / "orchestrator"
    loose = sorted(p.name for p in top.glob("*.py") if p.name not in ("__init__.py", "__main__.py"))
    assert loose == [], f"modules outside a concern's subpackage: {loose}"
    found = {p.parent.name for p in top.glob("*/__init__.py")}
    assert found == CONCERNS


def test_the_pure_packages_import_nothing_of_the_orchestrator():
    graph = import_graph()
    bad = [
        f"{m} imports {t}"
        for m, targets in graph.items()
        if m.split(".")[1] in ("agents", "plant", "messages")
        for t in targets
        if t.startswith("ringmpc.orchestrator")
    ]
    assert bad == []


def test_every_package_is_installed_by_the_build_under_ringmpc():
    setuptools = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    packages = {
        module_name(p.parent) for pkg in PACKAGES for p in (ROOT / pkg).rglob("__init__.py")
    }
    assert set(setuptools["packages"]) == packages | {"ringmpc"}
    assert setuptools["package-dir"] == {"ringmpc": "ringmpc"} | {
        f"ringmpc.{pkg}": pkg for pkg in PACKAGES
    }
    for pkg in PACKAGES:  # the same tree in a checkout, for tools that read files (mypy)
        assert (ROOT / "ringmpc" / pkg).resolve() == ROOT / pkg


def test_every_import_of_ours_goes_through_ringmpc():
    """No module imports a top-level ``agents``, ``plant``, ... (a checkout has them on the
    path, an installed ringmpc does not)."""
    sources = [
        p for d in (*PACKAGES, "tests", "benchmarks", "tools") for p in (ROOT / d).rglob("*.py")
    ]
    bad = []
    for path in sources:
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            bad += [f"{path.relative_to(ROOT)}: {n}" for n in names if n.split(".")[0] in PACKAGES]
    assert bad == []
