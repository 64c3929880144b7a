"""Hosts as Linux network namespaces (`ringmpc swarm --netns-hosts H`,
orchestrator/swarm/netns.py): real namespaces, veth pairs and a bridge, each node in its
host's network stack; the swarm equals the in-process run, and nothing it made is left after
any ending, a SIGKILLed orchestrator's included."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from ringmpc.messages.names import Role
from ringmpc.orchestrator.scenario import Scenario, as_built
from ringmpc.orchestrator.sim.results import summarize
from ringmpc.orchestrator.sim.runner import run_in_process
from ringmpc.orchestrator.swarm import netns
from ringmpc.orchestrator.swarm.faults import held_steps
from ringmpc.orchestrator.swarm.live import RUN_CARD
from ringmpc.orchestrator.swarm.supervisor import Swarm, SwarmOptions
from ringmpc.plant.protocol import PlantProtocol, PutHold, PutSense
from tests.cli_main import ringmpc_in_process
from tests.swarm_equal import assert_traces_equal
from tests.swarm_watch import run_beside
from tests.test_swarm import ROOT, kill_all, processes_with

NO_NETNS = netns.available()
needs_netns = pytest.mark.skipif(NO_NETNS is not None, reason=NO_NETNS or "")


def ring(steps: int) -> Scenario:
    return (
        Scenario()
        .replace("ring", satellites=12, deorbit_ids=[5, 9], deorbit=2)
        .replace("run", steps=steps)
    )


def made_by(tag: str) -> dict[str, list[str]]:
    """What of a cluster tagged ``tag`` exists now."""
    return {kind: [n for n in names if tag in n] for kind, names in netns.leftovers().items()}


def net_of(pid: int) -> int:
    """The inode of a process's network namespace."""
    return os.stat(f"/proc/{pid}/ns/net").st_ino


@pytest.mark.swarm
@needs_netns
def test_a_cluster_gives_each_host_its_own_address_and_its_link_can_go_down_and_come_back(
    netns_hosts,
):
    cluster = netns_hosts(2)
    try:
        a, b = cluster.hosts

        def reach(src, dst) -> bool:
            code = (
                "import socket,sys\ntry: socket.create_connection((sys.argv[1], 9), 1)\n"
                "except ConnectionRefusedError: sys.exit(0)\nexcept OSError: sys.exit(1)"
            )
            proc = subprocess.run(["ip", "netns", "exec", src.netns, sys.executable, "-c", code,
                                   dst.address], timeout=20)  # fmt: skip
            return proc.returncode == 0  # refused: the host answered (nothing listens on 9)

        assert a.address != b.address and reach(a, b) and reach(b, a)
        cluster.link_down(1)
        assert not reach(a, b)
        cluster.link_up(1)
        assert reach(a, b)
    finally:
        cluster.down()
    assert made_by(cluster.tag) == {"netns": [], "links": []}


@pytest.mark.swarm
@needs_netns
def test_a_swarm_over_three_namespaced_hosts_flies_the_in_process_run(tmp_path):
    """Three hosts, a router in each meshed over their addresses, the plant on the first, the
    agents in blocks over all three: every node runs in its host's namespace, the run equals
    the in-process one bit for bit, and every namespace, link and process is gone after."""
    scenario = ring(steps=40)
    swarm = Swarm(scenario, tmp_path / "swarm", SwarmOptions(viewer="none", hosts=3, netns=True))
    where: dict[str, int] = {}

    def look() -> None:  # once every agent is up: each child's network namespace
        until = time.monotonic() + 60
        while time.monotonic() < until and swarm.last_truth_step < 2:
            time.sleep(0.05)
        for child in swarm.children:
            if child.running:
                where[child.name] = net_of(child.proc.pid)

    watcher = threading.Thread(target=look, daemon=True)
    result = run_beside(swarm, watcher, join_s=60)
    assert result["complete"] is True
    expected = run_in_process(scenario).traces
    assert_traces_equal(swarm.out_dir, expected)

    hosts = swarm.cluster.hosts
    assert len(set(where.values())) == 3, where  # three stacks, not the machine's
    assert where["plant"] == where["router"] != where["router-host-1"] != where["router-host-2"]
    for sat in scenario.survivor_ids():
        host = swarm.nodes.host_of(sat)
        router = "router" if host == 0 else f"router-host-{host}"
        assert where[f"agent-{sat}"] == where[router], (sat, host)
    assert {swarm.nodes.host_of(s) for s in scenario.survivor_ids()} == {0, 1, 2}
    assert net_of(os.getpid()) not in where.values()
    assert made_by(swarm.cluster.tag) == {"netns": [], "links": []}
    assert not processes_with(swarm.run_id)
    assert swarm.endpoint == hosts[0].router and hosts[0].address.startswith("198.18.")


@pytest.mark.swarm
@needs_netns
def test_a_sigkilled_orchestrator_leaves_no_namespace_link_or_process(tmp_path):
    out = tmp_path / "swarm"
    proc = subprocess.Popen(
        [sys.executable, "-m", "ringmpc.orchestrator", "swarm", "--netns-hosts", "2", "--sats",
         "8", "--deorbit", "1", "--steps", "5000", "--viewer", "none", "--out", str(out)],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        until = time.monotonic() + 60
        while not (out / RUN_CARD).exists() and time.monotonic() < until:
            time.sleep(0.05)
        card = json.loads((out / RUN_CARD).read_text())
        tag = card["hosts"][0]["netns"].split("-")[1]
        time.sleep(1.0)  # stepping
        assert made_by(tag)["netns"] and processes_with(card["run_id"])
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        until = time.monotonic() + 20
        while time.monotonic() < until and (
            any(made_by(tag).values()) or processes_with(card["run_id"])
            or processes_with(f"--keep {tag}")
        ):  # fmt: skip
            time.sleep(0.2)
        assert made_by(tag) == {"netns": [], "links": []}
        assert not processes_with(card["run_id"])
        assert not processes_with(f"--keep {tag}"), "the keeper ends once it has removed them"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        kill_all(processes_with(str(out)))


@pytest.mark.parametrize(
    ("flags", "why"),
    [
        (["--connect", "tcp/127.0.0.1:7447"], "--netns-hosts: runs its own routers"),
        (["--secure"], "--netns-hosts: --secure needs the one router"),
    ],
)
def test_netns_hosts_refuse_what_they_cannot_run_before_anything_starts(tmp_path, flags, why):
    proc = ringmpc_in_process("swarm", "--netns-hosts", "2", *flags, "--dry-run", "--out",
                              str(tmp_path / "o"))  # fmt: skip
    assert proc.returncode == 2, proc
    expected = why if NO_NETNS is None else f"--netns-hosts: {NO_NETNS}"
    assert expected in proc.stderr and proc.stderr.count("\n") == 1, proc.stderr


# Faults at the network level ----------------------------------------------------------------


def test_a_held_step_goes_on_only_once_the_orchestrator_carried_out_its_faults():
    """The plant asks at step 3 (held) and sends nothing of it until released; an unanswered
    hold is asked again, and after ``ready_s`` the step goes on without (counted)."""
    scenario = ring(6).replace("faults", host_outages=[[1, 3, 3]])
    assert held_steps(scenario.faults) == (3, 4)
    plant = PlantProtocol(as_built(scenario).world, 0.0, 10.0, time.perf_counter, holds=(3, 4))
    for sat in plant.ids:
        plant.on_presence(Role.AGENT, sat, appeared=True, alive=True)
    sent = plant.poll(0.0)  # steps 0..2 at once: their deadline is zero
    assert {p.message.step for p in sent if isinstance(p, PutSense)} == {0, 1, 2}
    assert sent[-1] == PutHold(3), "step 3 is asked for, not sent"
    assert plant.poll(0.9) == [] and plant.poll(1.1) == [PutHold(3)], "asked again each second"
    plant.on_released(3)
    puts = plant.poll(1.2)
    assert {p.message.step for p in puts if isinstance(p, PutSense)} == {3}
    assert puts[-1] == PutHold(4)  # step 3's deadline is zero: at once at step 4's hold
    assert plant.poll(11.1) == [PutHold(4)]  # asked again while it waits
    puts = plant.poll(11.3)  # ready_s (10 s) after it was first asked: it goes on without
    assert {p.message.step for p in puts if isinstance(p, PutSense)} == {4, 5}  # 5: not held
    assert plant.counts["holds_unanswered"] == 1


def host_faulted(tmp_path, steps: int, deadline_s: float, **faults) -> tuple[Swarm, dict]:
    scenario = ring(steps).replace("faults", **faults)
    options = SwarmOptions(viewer="none", hosts=3, netns=True, deadline_s=deadline_s)
    swarm = Swarm(scenario, tmp_path / "swarm", options)
    result = run_beside(swarm, threading.Thread(target=lambda: None), join_s=5)
    assert made_by(swarm.cluster.tag) == {"netns": [], "links": []}
    assert not processes_with(swarm.run_id)
    return swarm, result


@pytest.mark.swarm
@needs_netns
def test_a_host_cut_off_for_three_steps_degrades_and_recovers_as_its_partition_predicts(tmp_path):
    """Host 2's interface down in steps 60..62, host 1's router SIGKILLed and restarted at 120.
    Host 2's satellites miss their commands while cut off (they get no sensing either: a
    partition of the same steps still senses and commands them), the lockstep is back the
    step after the link, and the ring ends where the partition run ends it."""
    faults = {"host_outages": [[2, 60, 62]], "host_router_restarts": [[1, 120]]}
    swarm, result = host_faulted(tmp_path, steps=300, deadline_s=1.0, **faults)
    assert result["complete"] is True
    cut, other = result["hosts"]["2"], result["hosts"]["1"]
    assert [(e["fault"], e["step"]) for e in cut["faults"]] == [("link_down", 60), ("link_up", 63)]
    assert [(e["fault"], e["step"]) for e in other["faults"]] == [("router_restart", 120)]
    sats = len(cut["satellites"])  # the first step's may have come before the link went
    assert 2 * sats <= cut["commands_missed"] <= 5 * sats and cut["steps_with_a_miss"] <= 5, cut
    (back,) = cut["recoveries"]
    assert back["up_at_step"] == 63 and back["steps"] <= 2, back  # within the lease (10 s)
    assert other["commands_missed"] <= len(other["satellites"]), other
    assert result["hosts"]["0"]["commands_missed"] == 0

    partition = ring(300).replace("faults", partitions=[[60, 62, *cut["satellites"]]])
    predicted = summarize(run_in_process(partition))
    # both re-space to metres; the cut-off satellites flew uncontrolled for 3 steps and their
    # neighbors without their plans, so a little more delta-v is spent catching up
    flown, expected = result["position_error_km"]["mean"], predicted["position_error_km"]["mean"]
    assert flown <= 2 * expected + 0.005, (flown, expected)
    change = result["delta_v_m_s"] / predicted["delta_v_m_s"] - 1
    assert abs(change) < 0.05, (result["delta_v_m_s"], predicted["delta_v_m_s"])


@pytest.mark.swarm
@needs_netns
def test_a_host_unplugged_for_good_ends_its_agents_and_the_run_goes_on(tmp_path):
    swarm, result = host_faulted(tmp_path, steps=40, deadline_s=0.5, host_unplugs=[[2, 10]])
    assert result["complete"] is True
    cut = result["hosts"]["2"]
    assert [(e["fault"], e["step"]) for e in cut["faults"]] == [("unplug", 10)]
    sats = len(cut["satellites"])  # step 10's commands may have come before the cut
    assert 29 * sats <= cut["commands_missed"] <= 30 * sats, cut
    # the rest of the mesh stalls for a moment: the routers' sends to the vanished host block
    # until its link is closed (after --dead-link-s, 1 s), a few steps of 0.5 s
    for host in ("0", "1"):
        assert result["hosts"][host]["steps_with_a_miss"] <= 4, result["hosts"][host]
    assert "deaths" not in result  # cut off by the schedule: not a failure


def test_network_faults_need_namespaced_hosts_and_never_cut_the_plants(tmp_path):
    def refused(*flags) -> str:
        proc = ringmpc_in_process("swarm", *flags, "--dry-run", "--out", str(tmp_path / "o"))
        assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc
        return proc.stderr

    assert "need --netns-hosts" in refused("--host-down", "1,5,9")
    assert "(host 0 holds the plant)" in refused("--netns-hosts", "2", "--host-down", "0,5,9")
    assert "host 3 does not exist" in refused("--netns-hosts", "2", "--host-unplug", "3@5")


@pytest.mark.swarm
@needs_netns
def test_a_delay_is_refused_in_one_line_where_netem_is_missing(tmp_path):
    proc = ringmpc_in_process("swarm", "--netns-hosts", "2", "--host-delay", "1,5,9,20",
                              "--dry-run", "--out", str(tmp_path / "o"))  # fmt: skip
    if netns.netem_available():
        assert proc.returncode == 0, proc.stderr
    else:
        assert proc.returncode == 2 and "tc netem is not available" in proc.stderr, proc.stderr
