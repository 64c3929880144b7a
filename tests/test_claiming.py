"""Agents started without --sat claim satellites from the plant (real processes, loopback)."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh

from ringmpc.messages.transport import free_loopback_port, router_config
from ringmpc.plant.trace_file import load_traces
from tests.test_swarm import stop_processes, wait_for_step

pytestmark = pytest.mark.swarm  # every test here starts processes

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = """
[ring]
satellites = 8
deorbit_ids = [5, 6]
[controller]
kind = "dmpc-is"
[run]
steps = {steps}
"""
CLAIMED = re.compile(r"claimed satellite (\d+)")


def start(args, log: Path) -> subprocess.Popen:
    with open(log, "wb") as fh:
        return subprocess.Popen(
            [sys.executable, "-m", "ringmpc.orchestrator", *args], cwd=ROOT, stdout=fh, stderr=fh
        )


def claimed(log: Path, timeout_s: float = 60.0) -> int:
    until = time.monotonic() + timeout_s
    while time.monotonic() < until:
        found = CLAIMED.search(log.read_text())
        if found:
            return int(found.group(1))
        time.sleep(0.05)
    raise AssertionError(f"no claim in {log}: {log.read_text()[-500:]}")


def common(tmp_path: Path, endpoint: str, steps: int) -> list[str]:
    scenario = tmp_path / "s.toml"
    scenario.write_text(SCENARIO.format(steps=steps))
    return ["--scenario", str(scenario), "--run", "claims", "--connect", endpoint]


def fly(tmp_path: Path, steps: int, agents: list[list[str]]) -> list[Path]:
    """A router, `ringmpc plant` and one `ringmpc agent` per entry of ``agents`` (its extra
    flags), until the plant is done and every agent has exited; the agents' logs."""
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    args = common(tmp_path, endpoint, steps=steps)
    procs = []
    with zenoh.open(router_config(endpoint)):
        try:
            procs.append(start(["plant", *args, "--out", str(tmp_path)], tmp_path / "plant.log"))
            logs = [tmp_path / f"agent{i}.log" for i in range(len(agents))]
            procs += [start(["agent", *args, *a], log) for a, log in zip(agents, logs, strict=True)]
            assert procs[0].wait(120) == 0, (tmp_path / "plant.log").read_text()[-800:]
            for p in procs[1:]:
                assert p.wait(60) == 0, "an agent exits by itself once the run is over"
        finally:
            stop_processes(procs)
    return logs


def test_anonymous_agents_get_distinct_satellites(tmp_path):
    ids = [claimed(log) for log in fly(tmp_path, 4, [[]] * 6)]
    assert sorted(ids) == [0, 1, 2, 3, 4, 7], "every survivor claimed exactly once"
    _traces, meta = load_traces(tmp_path / "swarm_traces.npz")
    assert meta["status"] == "complete" and sum(meta["deadline_misses"]) == 0


def test_a_restarted_agent_reclaims_the_orphaned_satellite(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    args = common(tmp_path, endpoint, steps=400)  # the run must outlast the new agent's start
    procs = []
    with zenoh.open(router_config(endpoint)):
        try:
            plant = ["plant", *args, "--out", str(tmp_path), "--deadline-s", "0.3"]
            procs.append(start(plant, tmp_path / "plant.log"))
            logs = [tmp_path / f"agent{i}.log" for i in range(6)]
            procs += [start(["agent", *args, "--deadline-s", "0.3"], log) for log in logs]
            ids = [claimed(log) for log in logs]
            wait_for_step(int(endpoint.rsplit(":", 1)[1]), 2)  # it steps
            victim = procs[1 + 2]
            victim.send_signal(signal.SIGKILL)
            victim.wait(10)
            again = ["agent", *args, "--deadline-s", "0.3"]
            procs.append(start(again, tmp_path / "again.log"))
            assert claimed(tmp_path / "again.log") == ids[2], "the orphan is claimed again"
            assert procs[0].wait(180) == 0
        finally:
            stop_processes(procs)
    _traces, meta = load_traces(tmp_path / "swarm_traces.npz")
    assert meta["status"] == "complete"
    assert meta["counters"]["claims"] == 7
    misses = dict(zip(meta["ids"], meta["deadline_misses"], strict=True))
    orphan = misses.pop(ids[2])
    assert 0 < orphan < 400, "uncontrolled while no agent had it, controlled again after"
    assert max(misses.values()) <= 1, "the others never waited on the dead one"


def test_agent_hosts_claim_several_satellites_each_and_fly_the_in_process_run(tmp_path):
    """`ringmpc agent --agents 4` twice, for 6 survivors: the hosts claim at the same time,
    at most 4 each, stop asking once the plant has none left, and fly the in-process run."""
    import numpy as np

    from ringmpc.orchestrator.scenario import load_scenario
    from ringmpc.orchestrator.sim.runner import run_in_process

    logs = fly(tmp_path, 6, [["--agents", "4"]] * 2)
    ids = [sorted(int(i) for i in CLAIMED.findall(log.read_text())) for log in logs]
    assert all(1 <= len(i) <= 4 for i in ids), ids
    assert sorted(ids[0] + ids[1]) == [0, 1, 2, 3, 4, 7], "every survivor claimed exactly once"
    traces, meta = load_traces(tmp_path / "swarm_traces.npz")
    assert meta["status"] == "complete" and sum(meta["deadline_misses"]) == 0
    expected = run_in_process(load_scenario(tmp_path / "s.toml")).traces
    np.testing.assert_array_equal(traces.accel_rtn_m_s2, expected.accel_rtn_m_s2)
