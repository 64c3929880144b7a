"""Many agents per process (agents/host_node.py): real processes over a real router, the
same run as one agent per process and as the in-process run, bit for bit."""

from __future__ import annotations

import pytest

from ringmpc.agents.host_node import AGENTS_PER_SESSION
from ringmpc.orchestrator.scenario import Scenario
from ringmpc.orchestrator.sim.runner import run_in_process
from ringmpc.orchestrator.swarm.supervisor import SwarmOptions, run_swarm
from tests.cli_main import ringmpc_in_process
from tests.swarm_equal import assert_traces_equal
from tests.test_swarm import ROOT, kill_all, processes_with


def small(kind: str, steps: int = 16) -> Scenario:
    return (
        Scenario()
        .replace("ring", satellites=9, deorbit_ids=[2, 5], deorbit=2)
        .replace("controller", kind=kind)
        .replace("run", steps=steps)
    )


def run_hosted(scenario: Scenario, out, k: int) -> dict:
    result = run_swarm(scenario, out, SwarmOptions(viewer="none", agents_per_process=k))
    kill_all(processes_with(result["messaging"]["run_id"]))
    assert not processes_with(result["messaging"]["run_id"]), "every host stopped"
    return result


def fly_hosted_as_in_process(scenario: Scenario, out, k: int) -> dict:
    """The hosted swarm's result, after checking that it flew the in-process run bit for bit."""
    expected = run_in_process(scenario).traces
    result = run_hosted(scenario, out, k)
    assert result["complete"] is True
    assert_traces_equal(out, expected)
    return result


@pytest.mark.swarm
@pytest.mark.parametrize(("kind", "k"), [("dmpc-is", 3), ("dmpc-is", 4), ("dmpc-coop", 4)])
def test_hosted_agents_fly_the_in_process_run(tmp_path, kind, k):
    scenario = small(kind)
    result = fly_hosted_as_in_process(scenario, tmp_path / "swarm", k)
    msg = result["messaging"]
    hosts = -(-7 // k)  # 7 survivors, k to a process
    assert msg["processes"] == 2 + hosts, "the router, the plant and the hosts"
    agents = {n: c for n, c in msg["nodes"].items() if n.startswith("agent")}
    assert len(agents) == 7, "every hosted agent reports on its own"
    rounds = scenario.controller.iterations if kind == "dmpc-coop" else 1
    assert all(c["messages_sent"] == (1 + rounds) * scenario.run.steps for c in agents.values())
    survivors = scenario.survivor_ids()
    groups = [survivors[i : i + k] for i in range(0, 7, k)]
    for group in groups:  # in id order, k to a process
        assert all(agents[f"agent-{sat}"]["agents_in_process"] == len(group) for sat in group)
        assert all(agents[f"agent-{sat}"]["sessions_in_process"] == 1 for sat in group)
    assert msg["deadline_misses"] == 0 and msg["rejected"] == 0


@pytest.mark.swarm
def test_a_host_of_more_agents_than_a_session_takes_splits_them_and_flies_the_run(tmp_path):
    """34 agents in one process: a session for the first AGENTS_PER_SESSION, one for the
    rest, so round messages go both inside a session and through the router between two."""
    scenario = (
        Scenario()
        .replace("ring", satellites=36, deorbit_ids=[3, 20], deorbit=2)
        .replace("controller", kind="dmpc-coop")
        .replace("run", steps=8)
    )
    result = fly_hosted_as_in_process(scenario, tmp_path / "swarm", 34)
    msg = result["messaging"]
    agents = {n: c for n, c in msg["nodes"].items() if n.startswith("agent")}
    assert len(agents) == 34 and msg["processes"] == 3
    sessions = -(-34 // AGENTS_PER_SESSION)
    assert sessions == 2, "the test needs a host of more than one session"
    assert all(c["sessions_in_process"] == sessions for c in agents.values())
    assert msg["deadline_misses"] == 0 and msg["rejected"] == 0


@pytest.mark.swarm
def test_a_hosted_agent_that_deorbits_leaves_alone(tmp_path):
    """Satellite 4 leaves at step 6 under lossy links; its host's other agents fly on."""
    scenario = small("dmpc-is", steps=14).replace("faults", deorbits=[[4, 6]], link_drop=0.2)
    result = fly_hosted_as_in_process(scenario, tmp_path / "swarm", 4)
    assert result["messaging"]["deadline_misses"] == 0, "nobody waits for the one that left"
    assert result["faults"]["total"]["dropped"] > 0
    assert result["messaging"]["nodes"]["agent-4"]["steps"] == 6


@pytest.mark.swarm
def test_agents_the_schedule_crashes_are_hosted_alone_and_the_rest_fly_on(tmp_path):
    """With K = 4, satellite 3 crashes at step 4 and restarts at 8, satellite 6 crashes for
    good at 5: each is a process of its own, SIGKILLed alone; the hosts of the others fly
    on, and the run is the in-process one bit for bit."""
    scenario = small("dmpc-is", steps=14).replace("faults", crashes=[[3, 4, 8], [6, 5]])
    expected = run_in_process(scenario)
    result = run_hosted(scenario, tmp_path / "swarm", 4)
    assert result["complete"] is True
    assert_traces_equal(tmp_path / "swarm", expected.traces)
    msg = result["messaging"]
    # the router, the plant, hosts [0, 1, 4, 7] and [8], agents 3 and 6, 3's restart
    assert msg["processes"] == 7
    nodes = msg["nodes"]
    assert nodes["agent-0"]["agents_in_process"] == 4 and nodes["agent-8"]["agents_in_process"] == 1
    assert result["faults"]["total"]["crashes"] == 2 and result["faults"]["total"]["restarts"] == 1
    for sat in (0, 1, 4, 7, 8):
        assert nodes[f"agent-{sat}"]["steps"] == 14, "a neighbor's crash stops no host"


@pytest.mark.parametrize(
    ("flags", "words"),
    [
        (["--controller", "centmpc"], "centmpc has no agents"),
        (["--secure"], "--secure binds each agent's process"),
        (["--agents-per-process", "0"], "must be >= 1"),
    ],
)
def test_hosting_that_cannot_work_is_refused_before_anything_starts(tmp_path, flags, words):
    out = tmp_path / "x"
    args = [
        "swarm",
        "--sats",
        "8",
        "--deorbit-ids",
        "2",
        "--steps",
        "3",
        "--agents-per-process",
        "2",
    ]
    args += flags
    proc = ringmpc_in_process(*args, "--out", str(out), cwd=ROOT)
    assert proc.returncode == 2
    assert words in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert not out.exists()


@pytest.mark.swarm
@pytest.mark.parametrize("k", [1, 2])
def test_a_shell_over_three_hosts_in_a_router_mesh_flies_the_one_host_run(tmp_path, k):
    """Three routers on loopback as three hosts, a plane on each (the plant and the viewer
    on the first): the same run as the in-process one, bit for bit. An agent on the third
    host reaches the plant only through the mesh."""
    from ringmpc.orchestrator.scenario import scenario_from_dict
    from ringmpc.orchestrator.swarm.supervisor import Swarm

    scenario = scenario_from_dict({
        "orbit": {"inclination_deg": 53.0},
        "ring": {"satellites": 12, "deorbit_ids": [1, 6], "deorbit": 2},
        "shell": {"planes": 3, "phasing": 1},
        "run": {"steps": 10},
    })  # fmt: skip
    expected = run_in_process(scenario).traces
    options = SwarmOptions(viewer="save", agents_per_process=k, hosts=3)
    swarm = Swarm(scenario, tmp_path / "swarm", options)
    result = run_swarm(scenario, tmp_path / "swarm", options, swarm=swarm)
    try:
        assert result["complete"] is True
        assert_traces_equal(tmp_path / "swarm", expected)
        assert result["messaging"]["router_processes"] == 3
        assert result["viewer"]["steps_logged"] == 11
        ends = swarm.nodes.endpoints
        assert len(set(ends)) == 3 and ends[0] == swarm.endpoint, "the plant's router first"
        for name, args in swarm.nodes.controller_args(swarm.endpoint).items():
            sats = args[args.index("--sats" if k > 1 else "--sat") + 1].split(",")
            planes = {int(sat) // 4 for sat in sats}
            assert len(planes) == 1, (name, sats)
            assert args[args.index("--connect") + 1] == ends[planes.pop()]
    finally:
        kill_all(processes_with(result["messaging"]["run_id"]))
    assert not processes_with(result["messaging"]["run_id"])


@pytest.mark.parametrize(
    ("flags", "words"),
    [
        (["--connect", "tcp/127.0.0.1:9"], "--hosts: runs its own mesh of routers"),
        (["--router-restart", "2"], "--hosts: router restarts need the one router"),
        (["--secure"], "--hosts: --secure needs the one router"),
    ],
)
def test_a_mesh_that_cannot_work_is_refused(tmp_path, flags, words):
    out = tmp_path / "x"
    args = ["swarm", "--sats", "8", "--deorbit-ids", "2", "--steps", "3", "--hosts", "2", *flags]
    proc = ringmpc_in_process(*args, "--out", str(out), cwd=ROOT)
    assert proc.returncode == 2
    assert words in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert not out.exists()
