"""No child outlives the orchestrator: SIGKILL it (start-up, mid-run) and every node, the
router included, stops by itself within seconds; the router's port closes and the run's
passwords are deleted. Real processes on loopback."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from ringmpc.messages.names import Role
from ringmpc.messages.schemas import MAX_AHEAD
from ringmpc.messages.security import DICTIONARY_FILE
from ringmpc.messages.signals import ENV_PARENT_PID, StopFlag
from ringmpc.orchestrator.sim.results import human_summary, read_traces
from ringmpc.orchestrator.sim.runner import run_in_process
from ringmpc.orchestrator.swarm.supervisor import STOP_GRACE_S, Swarm, SwarmOptions
from ringmpc.plant.trace_file import load_traces
from tests.swarm_equal import assert_traces_equal
from tests.swarm_watch import AtStep, run_beside
from tests.test_swarm import (
    ROOT,
    command_line,
    kill_all,
    port_open,
    processes_with,
    router_port,
    small,
    wait_for_step,
)

GONE_WITHIN_S = 10.0  # parent poll 0.25 s, the router's 2 s grace, the plant's flush


def start_swarm(out: Path, *flags: str, env: dict | None = None) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "ringmpc.orchestrator", "swarm", "--sats", "8", "--deorbit", "2",
         "--steps", "5000", "--out", str(out), *flags],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
        env=env,
    )  # fmt: skip


def secure_dir(pids) -> Path | None:
    for pid in pids:
        cmd = command_line(pid)
        if b"--secure-dir" in cmd:
            return Path(cmd[cmd.index(b"--secure-dir") + 1].decode())
    return None


def run_id(pids) -> str:
    for pid in pids:
        cmd = command_line(pid)
        if b"--run" in cmd:
            return cmd[cmd.index(b"--run") + 1].decode()
    raise AssertionError("no process names its run")


def wait_until(condition, timeout_s: float) -> bool:
    until = time.monotonic() + timeout_s
    while time.monotonic() < until:
        if condition():
            return True
        time.sleep(0.1)
    return condition()


@pytest.mark.swarm
@pytest.mark.parametrize("when", ["start-up", "mid-run"])
def test_a_killed_orchestrator_leaves_no_process_port_or_secret(tmp_path, when):
    # the run's temporary folder, empty again after the SIGKILL (short: a Unix socket's path
    # in it must stay under 104 bytes)
    scratch = Path(tempfile.mkdtemp(prefix="rk-"))
    orch = start_swarm(tmp_path / "run", "--secure", "--viewer", "save",
                       env=os.environ | {"TMPDIR": str(scratch)})  # fmt: skip
    marker = f"--run r{orch.pid}-"
    try:
        # start-up: as soon as the router is up (the viewer, started first, is still importing)
        wanted = 1 if when == "start-up" else 9
        assert wait_until(
            lambda: (
                len(processes_with(marker)) >= wanted
                and secure_dir(processes_with(marker)) is not None
            ),
            60,
        )
        children = processes_with(marker)
        port, secrets = router_port(children), secure_dir(children)
        assert secrets is not None and secrets.is_dir()
        if when == "mid-run":  # as the orchestrator's user: its password is in the dictionary
            users = dict(
                line.split(":", 1) for line in (secrets / DICTIONARY_FILE).read_text().split()
            )
            auth = {
                "transport/auth/usrpwd/user": Role.ORCHESTRATOR,
                "transport/auth/usrpwd/password": users[Role.ORCHESTRATOR],
            }
            wait_for_step(port, 3, auth=auth, run=run_id(children))
        orch.send_signal(signal.SIGKILL)
        orch.wait(10)
        t0 = time.monotonic()
        assert wait_until(lambda: not processes_with(marker), GONE_WITHIN_S), (
            f"still running {GONE_WITHIN_S} s after the orchestrator died: {processes_with(marker)}"
        )
        gone_s = time.monotonic() - t0
        assert wait_until(lambda: not port_open(port), 2.0), "the router's port is closed"
        assert not secrets.exists(), "the run's passwords are deleted"
        assert wait_until(lambda: not any(scratch.iterdir()), 2.0), list(scratch.iterdir())
        print(f"{when}: every child gone {gone_s:.1f} s after the SIGKILL")
    finally:
        if orch.poll() is None:
            orch.kill()
            orch.wait()
        kill_all(processes_with(marker))
        shutil.rmtree(scratch, ignore_errors=True)


@pytest.mark.swarm
def test_the_parent_watch_stops_a_node_whose_parent_dies(tmp_path):
    """The watch itself, on a bare child: its parent (a shell) exits, the flag is set."""
    script = (
        "import sys, time; from messages.signals import StopFlag\n"
        "stop = StopFlag().install(); until = time.monotonic() + 20\n"
        "while not stop.stopped and time.monotonic() < until: time.sleep(0.05)\n"
        "print('parent_gone' if stop.parent_gone else 'timeout', flush=True)\n"
    )
    out = tmp_path / "out.txt"
    # the shell starts the watcher with its own pid as the parent, then exits at once
    shell = subprocess.Popen(
        ["sh", "-c", f'{ENV_PARENT_PID}=$$ "$0" -c "$1" > "$2" & sleep 0.5', sys.executable,
         script, str(out)],
        cwd=ROOT,
    )  # fmt: skip
    assert shell.wait(10) == 0
    assert wait_until(lambda: out.exists() and out.read_text().strip() != "", 10)
    assert out.read_text().strip() == "parent_gone"


def test_without_the_variable_nothing_is_watched(monkeypatch):
    monkeypatch.delenv(ENV_PARENT_PID, raising=False)
    with StopFlag() as stop:
        time.sleep(0.6)
        assert not stop.stopped and not stop.parent_gone


@pytest.mark.swarm
def test_a_killed_plant_leaves_a_partial_result_of_every_step_seen_at_once(tmp_path):
    scenario = small("dmpc-is", steps=400)
    out = tmp_path / "swarm"
    swarm = Swarm(scenario, out, SwarmOptions(viewer="none"))
    watcher = AtStep(swarm, 5, Role.PLANT, lambda plant: plant.proc.send_signal(signal.SIGKILL))
    result = run_beside(swarm, watcher)
    took_s = time.monotonic() - watcher.acted_at
    assert result["complete"] is False and result["status"] == "plant killed by SIGKILL"
    assert result["traces_from"] == "orchestrator truths" and result["commands_known"] is False
    assert result["total_input"] is None and result["delta_v_m_s"] is None
    msg = result["messaging"]  # what only the plant knew: null, not 0
    assert msg["step_wall_ms"]["median"] is None and msg["stepping_s"] is None
    assert msg["deadline_misses"] is None and result["faults"]["total"]["restarts"] is None
    assert set(result["qp"].values()) == {None} and result["optimization_time_s"] is None
    assert "unknown" in human_summary(result)  # the summary line says so, not "0.000 ms"
    (death,) = result["deaths"]
    assert death["role"] == "plant" and death["exit"] == "killed by SIGKILL"
    assert took_s < STOP_GRACE_S, f"{took_s:.1f} s: the healthy run's grace was waited out"
    steps = result["steps"]
    assert 5 <= steps < 400
    saved = json.loads((out / "result.json").read_text())
    assert saved["status"] == result["status"] and saved["steps"] == steps
    # every step seen is the in-process run's, bit for bit
    expected = run_in_process(scenario.replace("run", steps=steps)).traces
    got = read_traces(out / "traces.csv")
    for column, index in (("x_eci_m", 0), ("vy_eci_m_s", 4)):
        want = expected.eci_m[:, :, index].ravel()  # rows: step-major, satellites in id order
        np.testing.assert_array_equal(got[column], want)
    assert not processes_with(swarm.run_id)


@pytest.mark.swarm
@pytest.mark.parametrize(
    ("freeze_s", "ahead", "steps"),
    # shorter than the Zenoh lease (10 s); longer, and until the plant is beyond the window
    [(3.0, 0, 100), (11.0, MAX_AHEAD + 20, 500)],
    ids=["within-the-lease", "past-the-lease-and-the-window"],
)
def test_a_frozen_agent_costs_only_its_own_steps_and_rejoins_when_it_thaws(
    tmp_path, freeze_s, ahead, steps
):
    scenario = small("dmpc-is", steps=steps)
    out = tmp_path / "swarm"
    swarm = Swarm(scenario, out, SwarmOptions(viewer="none", deadline_s=0.5))
    frozen: list[int] = []  # the steps at SIGSTOP and SIGCONT

    def freeze(agent) -> None:
        agent.proc.send_signal(signal.SIGSTOP)
        frozen.append(swarm.last_truth_step)
        thaw_at, until = time.monotonic() + freeze_s, time.monotonic() + 120
        while time.monotonic() < until and (
            time.monotonic() < thaw_at or swarm.last_truth_step - frozen[0] <= ahead
        ):
            time.sleep(0.01)
        agent.proc.send_signal(signal.SIGCONT)
        frozen.append(swarm.last_truth_step)

    watcher = AtStep(swarm, 5, "agent-3", freeze)
    result = run_beside(swarm, watcher)
    assert result["complete"] and len(frozen) == 2
    stopped, thawed = frozen
    assert thawed - stopped > ahead, "the plant ran on while the agent was frozen"
    assert thawed + 30 < steps, "the run goes on long enough after the thaw to tell"
    misses = result["messaging"]["deadline_misses_per_sat"]
    # a complete run whose misses pass 1 % of the commands due says so in its status
    share = sum(misses.values()) / (steps * len(misses))
    if share > 0.01:
        assert result["status"] == "complete-degraded", result.get("degraded")
        assert result["degraded"]["deadline_misses"] == sum(misses.values())
    else:
        assert "status" not in result and "degraded" not in result
    assert misses.pop("3") >= 1 and set(misses.values()) == {0}, "only the frozen one misses"
    traces = read_traces(out / "traces.csv")
    late = (traces["sat"] == 3) & (traces["qp_path"] == "missing")
    missed_steps = traces["step"][late]
    # Rejoining takes wall time, not steps: past the lease the agent's session is gone and
    # it reconnects (retry period up to 0.2 s) and subscribes again, while each step it
    # misses costs the 0.5 s deadline. Within 3 steps in every run but one, which took 4
    # under CI's load; 6 steps (3 s) still tells a rejoin from an agent that never comes back.
    assert missed_steps.min() >= stopped and missed_steps.max() <= thawed + 6, (
        f"frozen over steps {stopped}..{thawed}, missed {sorted(set(missed_steps))}"
    )
    _, meta = load_traces(out / "swarm_traces.npz")
    after_ms = 1e3 * float(np.median(meta["step_wall_s"][thawed + 5 :]))
    assert after_ms < 250, f"a step costs {after_ms:.0f} ms after the thaw (deadline 500 ms)"


@pytest.mark.swarm
def test_an_agent_host_that_dies_is_named_in_the_result_with_its_satellites(tmp_path):
    scenario = small("dmpc-is", steps=400, sats=12, ids=(2,))
    out = tmp_path / "swarm"
    swarm = Swarm(scenario, out, SwarmOptions(viewer="none", agents_per_process=4))
    group = swarm.nodes.agent_groups()[0]  # four satellites in one process
    killed: list[str] = []

    def kill(child) -> None:
        killed.append(child.name)
        child.proc.send_signal(signal.SIGKILL)

    watcher = AtStep(swarm, 5, f"agents-{group[0]}-{group[-1]}", kill)
    result = run_beside(swarm, watcher)
    assert len(killed) == 1
    (death,) = result["deaths"]
    assert death["process"] == killed[0] and death["role"] == "agent"
    assert death["exit"] == "killed by SIGKILL" and death["step"] >= 5
    assert len(death["satellites"]) == 4
    assert result["complete"] is False
    assert result["status"] == f"failed: {killed[0]} killed by SIGKILL at step {death['step']}"
    crashed = {s for s, row in result["faults"]["per_sat"].items() if row["crashes"]}
    assert crashed == {str(s) for s in death["satellites"]}
    assert result["faults"]["total"]["crashes"] == 4
    assert json.loads((out / "result.json").read_text())["deaths"] == result["deaths"]
    assert not processes_with(swarm.run_id)


@pytest.mark.swarm
def test_a_mesh_router_that_dies_is_named_with_the_satellites_it_carried(tmp_path):
    scenario = small("dmpc-is", steps=400, sats=12, ids=(2,))
    out = tmp_path / "swarm"
    swarm = Swarm(scenario, out, SwarmOptions(viewer="none", hosts=2))
    carried = swarm.nodes.carried_by(1)
    assert carried and set(carried) | set(swarm.nodes.carried_by(0)) == set(scenario.survivor_ids())
    watcher = AtStep(
        swarm, 5, "router-host-1", lambda child: child.proc.send_signal(signal.SIGKILL)
    )
    result = run_beside(swarm, watcher)
    (death,) = result["deaths"]
    assert death["process"] == "router-host-1" and death["role"] == "router"
    assert death["satellites"] == list(carried) and death["exit"] == "killed by SIGKILL"
    assert result["status"].startswith("failed: router-host-1 killed by SIGKILL at step")
    assert not processes_with(swarm.run_id)


@pytest.mark.swarm
def test_a_complete_run_with_too_many_missed_deadlines_says_it_is_degraded(tmp_path):
    scenario = small("dmpc-is", steps=60)  # 6 survivors: 360 commands due
    swarm = Swarm(scenario, tmp_path / "swarm", SwarmOptions(viewer="none", deadline_s=0.2))

    def freeze(agent) -> None:  # about 4 s / 0.2 s = 20 steps missed: over 1 %
        agent.proc.send_signal(signal.SIGSTOP)
        time.sleep(4.0)
        agent.proc.send_signal(signal.SIGCONT)

    result = run_beside(swarm, AtStep(swarm, 5, "agent-3", freeze))
    degraded = result["degraded"]
    assert result["complete"] is True and result["status"] == "complete-degraded"
    assert degraded["deadline_misses"] == result["messaging"]["deadline_misses"] > 3
    assert degraded["commands_due"] == 360 and degraded["share"] > degraded["threshold"] == 0.01


@pytest.mark.swarm
def test_sigterm_during_a_meshs_start_up_stops_it_there(tmp_path):
    out = tmp_path / "swarm"
    proc = subprocess.Popen(
        [sys.executable, "-m", "ringmpc", "swarm", "--hosts", "20", "--steps", "50",
         "--viewer", "none", "--out", str(out)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True,
    )  # fmt: skip
    try:
        assert wait_until(lambda: len(processes_with(str(out))) >= 5, 60.0), "never started"
        sent = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
        took_s = time.monotonic() - sent
    finally:
        kill_all(processes_with(str(out)))
    # before, the start-up ran to its end first (7 s with 30 routers on 2 cores); within a
    # phase now, and the routers' usage is not read on the way out
    assert took_s < 3.0, f"{took_s:.1f} s"
    assert proc.returncode == 143, err
    if (out / "result.json").exists():  # the plant was up: what it had is kept, said stopped
        result = json.loads((out / "result.json").read_text())
        assert result["complete"] is False and result["interrupted_by"] == "SIGTERM"
    else:
        assert "SIGTERM before the first step; nothing to write" in err
    assert wait_until(lambda: not processes_with(str(out)), GONE_WITHIN_S)


@pytest.mark.swarm
def test_a_killed_fork_server_leaves_its_nodes_running_and_the_run_complete(tmp_path):
    import multiprocessing.forkserver as mpfs

    scenario = small("dmpc-is", steps=80)
    out = tmp_path / "swarm"
    swarm = Swarm(scenario, out, SwarmOptions(viewer="none"))

    def kill_server(_plant) -> None:
        pid = mpfs._forkserver._forkserver_pid  # the server the nodes were forked from
        assert pid is not None
        os.kill(pid, signal.SIGKILL)

    result = run_beside(swarm, AtStep(swarm, 5, Role.PLANT, kill_server))
    assert result["complete"] is True and "deaths" not in result, result.get("status")
    assert result["fork_server_lost_at_step"] >= 5 and result["steps"] == 80
    assert_traces_equal(out, run_in_process(scenario).traces)
    assert not processes_with(swarm.run_id)
    # the next run gets a server of its own again, and forks from it
    again = run_beside(Swarm(scenario, tmp_path / "again", SwarmOptions(viewer="none")),
                       AtStep(swarm, 10**9, Role.PLANT, lambda _: None, timeout_s=0.0))  # fmt: skip
    assert again["complete"] and "fork_server_lost_at_step" not in again
    assert all(n.get("model_built") == 0 for name, n in again["messaging"]["nodes"].items()
               if name.startswith("agent"))  # fmt: skip


def _vm_size_bytes(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmSize:"):
            return int(line.split()[1]) * 1024
    raise AssertionError(f"no VmSize for {pid}")


@pytest.mark.swarm
def test_a_node_under_an_address_space_limit_is_named_and_stops_the_run(tmp_path):
    """Agent 3's address space capped 64 MiB below what it maps at step 5 (prlimit, as a
    container's limit would; capped at exactly that size, a process that frees before it grows
    may never fail: one run ended with no death). Whichever way it fails (Zenoh's receiving
    thread panics and leaves it deaf, Python's MemoryError, Rust's abort), the run stops at
    once, naming it and what failed."""
    import resource

    scenario = small("dmpc-is", steps=400)
    out = tmp_path / "swarm"
    swarm = Swarm(scenario, out, SwarmOptions(viewer="none", deadline_s=2.0))

    def cap(agent) -> None:
        size = _vm_size_bytes(agent.proc.pid) - 64 * 2**20
        resource.prlimit(agent.proc.pid, resource.RLIMIT_AS, (size, size))

    started = time.monotonic()
    result = run_beside(swarm, AtStep(swarm, 5, "agent-3", cap))
    took_s = time.monotonic() - started
    (death,) = result["deaths"]
    assert death["process"] == "agent-3" and death["satellites"] == [3], death
    named = ("MemoryError" in death["exit"] or "out of memory" in (death["said"] or "")
             or death["exit"] == "killed by SIGABRT")  # fmt: skip
    assert named, death
    assert result["status"].startswith("failed: agent-3 "), result["status"]
    assert result["steps"] < 100 and took_s < 60, (result["steps"], took_s)
    assert "Traceback" not in (out / "logs" / "agent-3.log").read_text()
    assert processes_with(swarm.run_id) == []
