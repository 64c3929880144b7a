"""compose.yaml and the Dockerfile, checked offline (there is no Docker engine here).

compose.yaml is validated against the Compose specification schema vendored by
check-jsonschema (no network), then every project service's command is parsed by the real
`ringmpc` argument parser. YAML is read with ruamel.yaml, a dependency of check-jsonschema.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import io
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
COMPOSE = REPO / "compose.yaml"
DOCKERFILE = REPO / "Dockerfile"
ENDPOINT = "tcp/router:7447"
APP = "/app"  # the Dockerfile's WORKDIR, where the repo is copied
PROJECT_SERVICES = ("plant", "agent", "viewer", "agent-host")
MESH = {"router-b": "tcp/router:7447", "agent-host": "tcp/router-b:7447"}  # profile "mesh"

_DEFAULTED = re.compile(r"\$\{(\w+):?-([^}]*)\}")


def interpolate(word: str) -> str:
    """Replace compose `${VAR:-default}` / `${VAR-default}` by its default."""
    out = _DEFAULTED.sub(lambda m: m.group(2), word)
    assert "$" not in out, f"compose interpolation without a default in {word!r}"
    return out


def load_compose() -> dict:
    from ruamel.yaml import YAML

    return YAML(typ="safe", pure=True).load(COMPOSE.read_text())


@pytest.fixture(scope="module")
def compose() -> dict:
    return load_compose()


def command_of(compose: dict, name: str) -> list[str]:
    command = compose["services"][name]["command"]
    assert isinstance(command, list), f"{name}: write command as a list (exec form)"
    return [interpolate(str(word)) for word in command]


def option(command: list[str], flag: str) -> list[str]:
    return [command[i + 1] for i, word in enumerate(command[:-1]) if word == flag]


@pytest.mark.swarm
def test_compose_matches_the_compose_spec_schema():
    assert importlib.util.find_spec("check_jsonschema"), "pip install -e '.[test]'"
    proc = subprocess.run(
        [sys.executable, "-m", "check_jsonschema", "--builtin-schema", "vendor.compose-spec"]
        + [str(COMPOSE)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr


@pytest.mark.parametrize("name", PROJECT_SERVICES)
def test_service_command_parses_with_the_real_cli(compose, name):
    from ringmpc.orchestrator.cli.main import build_parser

    parser = build_parser()
    command = command_of(compose, name)
    subcommands = sorted(
        next(a.choices for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    )
    if command[0] not in subcommands:
        pytest.fail(
            f"service {name!r} runs `ringmpc {command[0]}`, but ringmpc has no subcommand "
            f"{command[0]!r} (it has: {', '.join(subcommands)})"
        )
    stderr = io.StringIO()
    with contextlib.redirect_stderr(stderr):
        try:
            args = parser.parse_args(command)
        except SystemExit as exc:
            pytest.fail(f"service {name!r}: `ringmpc {' '.join(command)}` -> {exc.code}: "
                        f"{stderr.getvalue().strip()}")  # fmt: skip
    assert args.command == command[0]


@pytest.mark.parametrize("name", PROJECT_SERVICES)
def test_project_services_share_one_built_image(compose, name):
    service = compose["services"][name]
    assert service.get("build") == "."
    assert service.get("image") == compose["services"]["plant"]["image"]
    router = "router-b" if name in MESH else "router"
    assert service.get("depends_on") == [router]
    assert option(command_of(compose, name), "--connect") == [MESH.get(name, ENDPOINT)]
    assert len(option(command_of(compose, name), "--run")) == 1


def test_every_connect_endpoint_is_the_router(compose):
    """The one-host services use the router; the mesh's its second router, which joins it."""
    for name in compose["services"]:
        if name == "router":
            continue
        for endpoint in option(command_of(compose, name), "--connect"):
            assert endpoint == MESH.get(name, ENDPOINT), f"{name}: --connect {endpoint}"
    for name in MESH:
        assert compose["services"][name]["profiles"] == ["mesh"], "off by default"


def test_the_second_router_listens_like_the_first(compose):
    command = compose["services"]["router-b"]["command"]
    assert compose["services"]["router-b"]["image"] == compose["services"]["router"]["image"]
    assert option(command, "--listen") == ["tcp/0.0.0.0:7447"]
    assert "--no-multicast-scouting" in command


def test_run_id_comes_from_one_variable_with_a_default(compose):
    for name in PROJECT_SERVICES:
        raw = compose["services"][name]["command"]
        run = raw[raw.index("--run") + 1]
        assert run == "${RINGMPC_RUN:-demo}", f"{name}: --run {run}"


def test_agent_scales(compose):
    agent = compose["services"]["agent"]
    assert "container_name" not in agent, "a fixed container_name prevents --scale"
    assert "ports" not in agent, "host ports on agent collide when scaled"
    assert "--sat" not in command_of(compose, "agent"), "agents claim their satellite"


def test_router_listens_on_7447_without_multicast(compose):
    router = compose["services"]["router"]
    assert router["image"].startswith("eclipse/zenoh:1.")
    command = router["command"]
    assert "--no-multicast-scouting" in command
    assert option(command, "--listen") == ["tcp/0.0.0.0:7447"]


def test_outputs_go_to_the_results_volume(compose):
    assert "results" in (compose.get("volumes") or {})
    for name in ("plant", "viewer"):
        assert "results:/results" in compose["services"][name].get("volumes", []), name
        (out,) = option(command_of(compose, name), "--out")
        assert out.startswith("/results/"), f"{name}: --out {out}"


def test_scenario_file_exists_and_agent_count_matches(compose):
    from ringmpc.orchestrator.scenario import load_scenario

    paths = {
        p for name in PROJECT_SERVICES for p in option(command_of(compose, name), "--scenario")
    }
    assert len(paths) == 1, paths
    (path,) = paths
    assert path.startswith(APP + "/"), path
    local = REPO / path.removeprefix(APP + "/")
    assert local.is_file(), f"compose.yaml runs {path}, but {local.relative_to(REPO)} is missing"
    survivors = len(load_scenario(local).survivor_ids())
    (per_host,) = option(command_of(compose, "agent-host"), "--agents")
    ups = [line for line in COMPOSE.read_text().splitlines() if "docker compose" in line]
    counted = 0
    for line in (u for u in ups if " up " in u):  # every way up flies every survivor
        agents = re.findall(r"--scale agent=(\d+)", line)
        hosts = re.findall(r"--scale agent-host=(\d+)", line)
        if not agents:
            continue  # prose: "--scale agent=N"
        total = int(agents[0]) + (int(hosts[0]) * int(per_host) if hosts else 0)
        assert total == survivors, (line, survivors)
        counted += 1
    assert counted >= 3


def test_dockerfile_minimal():
    lines = [ln.strip() for ln in DOCKERFILE.read_text().splitlines()]
    lines = [ln for ln in lines if ln and not ln.startswith("#")]
    assert re.fullmatch(r"FROM python:3\.11(-slim)?", lines[0]), lines[0]
    assert f"WORKDIR {APP}" in lines
    assert any(ln.startswith("COPY . ") for ln in lines)
    assert any("pip install --no-cache-dir ." in ln for ln in lines)
    users = [ln.split()[1] for ln in lines if ln.startswith("USER ")]
    assert users and users[-1] not in ("root", "0"), users
    assert 'ENTRYPOINT ["ringmpc"]' in lines
    ignored = (REPO / ".dockerignore").read_text().split()
    for pattern in (".git", ".venv", "runs", "**/*.rrd"):
        assert pattern in ignored, pattern
    assert "scenarios" not in ignored


def test_the_compose_mesh_is_the_namespaced_layout(compose, tmp_path):
    """`docker compose --profile mesh up` and `ringmpc swarm --netns-hosts 2` are the same
    layout of the same nodes: a router per host, the second joined to the first; the plant and
    the viewer on the first host; the survivors' agents split between the hosts as the swarm
    splits them, each a client of its own host's router; and every service runs the program
    the swarm runs for that node (the node commands build their configuration from the
    scenario with the swarm's own SwarmNodes, orchestrator/cli/nodes.py)."""
    from ringmpc.orchestrator.scenario import build, load_scenario
    from ringmpc.orchestrator.swarm.nodes import SwarmNodes, SwarmOptions

    (path,) = option(command_of(compose, "plant"), "--scenario")
    run = build(load_scenario(REPO / path.removeprefix(APP + "/")))
    nodes = SwarmNodes(run, tmp_path, SwarmOptions(hosts=2, netns=True), "demo")
    nodes.endpoints = ["tcp/198.18.0.10:7447", "tcp/198.18.0.11:7447"]  # netns.Cluster's
    # what the swarm puts on each host: agents by host, their routers, the routers' peers
    swarm_agents = {h: len(nodes.carried_by(h)) for h in range(2)}
    endpoint_of = {sat: nodes.endpoint_of(sat, "") for sat in run.survivors}
    assert all(endpoint_of[s] == nodes.endpoints[nodes.host_of(s)] for s in run.survivors)
    second = nodes.router_args(nodes.endpoints[1], None, nodes.endpoints[:1])
    assert option(second, "--peer") == nodes.endpoints[:1], "host 1's router joins host 0's"

    # compose: host A is "router" and its clients, host B "router-b" and its clients
    host_of_router = {"tcp/router:7447": 0, "tcp/router-b:7447": 1}
    (up,) = [line for line in COMPOSE.read_text().splitlines() if "--profile mesh up" in line]
    scale = {name: int(n) for name, n in re.findall(r"--scale ([\w-]+)=(\d+)", up)}
    compose_agents = {0: 0, 1: 0}
    for name in ("agent", "agent-host"):
        command = command_of(compose, name)
        per_process = int((option(command, "--agents") or ["1"])[0])
        (connect,) = option(command, "--connect")
        compose_agents[host_of_router[connect]] += scale[name] * per_process
    assert compose_agents == swarm_agents
    (joins,) = option(compose["services"]["router-b"]["command"], "--connect")
    assert host_of_router[joins] == 0, "router-b joins the first host's router"
    for name in ("plant", "viewer"):
        assert host_of_router[option(command_of(compose, name), "--connect")[0]] == 0

    # the same programs: each service's node command runs the module the swarm forks
    modules = {
        "plant": nodes.plant_args("e")[1],
        "agent": next(iter(nodes.controller_args("e").values()))[1],
        "viewer": "ringmpc.orchestrator.viewer.node",
    }
    from ringmpc.orchestrator.cli import nodes as node_commands

    source = Path(node_commands.__file__).read_text()
    runs = {"plant": "ringmpc.plant.node", "agent": "ringmpc.agents.node",
            "viewer": "ringmpc.orchestrator.viewer.node"}  # fmt: skip
    for role, module in modules.items():
        assert runs[role].startswith(module), (role, module)
        assert f"from {runs[role]} import" in source, f"`ringmpc {role}` runs {runs[role]}"
