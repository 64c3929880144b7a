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

import numpy as np
import pytest

from ringmpc.orchestrator.scenario import Scenario
from ringmpc.orchestrator.sim.runner import run_in_process
from ringmpc.orchestrator.swarm import netns
from ringmpc.orchestrator.swarm.live import RUN_CARD
from ringmpc.orchestrator.swarm.supervisor import Swarm, SwarmOptions
from ringmpc.plant.trace_file import load_traces
from tests.cli_main import ringmpc_in_process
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
def test_a_cluster_gives_each_host_its_own_address_and_its_link_can_go_down_and_come_back():
    cluster = netns.Cluster("tst" + os.urandom(1).hex(), 2).up()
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
    got, _ = load_traces(swarm.out_dir / "swarm_traces.npz")
    np.testing.assert_array_equal(got.eci_m, expected.eci_m)
    np.testing.assert_array_equal(got.accel_rtn_m_s2, expected.accel_rtn_m_s2)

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
        ):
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
