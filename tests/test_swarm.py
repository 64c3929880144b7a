"""The swarm with real processes over a real Zenoh router on loopback.

Every process a test starts is stopped and reaped by the test (by PID), whatever happens.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from ringmpc.agents.params import MpcParams
from ringmpc.messages import keys
from ringmpc.messages.schemas import RunControl, Truth
from ringmpc.messages.transport import (
    LINGER_S,
    Bus,
    client_config,
    free_loopback_port,
    next_event,
    router_config,
)
from ringmpc.orchestrator.scenario import Scenario, build
from ringmpc.orchestrator.sim.runner import run_in_process
from ringmpc.orchestrator.swarm.supervisor import Swarm, SwarmOptions, run_swarm
from ringmpc.plant.trace_file import load_traces

ROOT = Path(__file__).resolve().parents[1]


def small(kind: str, steps: int = 20, sats: int = 8, ids=(2, 5)) -> Scenario:
    return (
        Scenario()
        .replace("ring", satellites=sats, deorbit_ids=list(ids), deorbit=len(ids))
        .replace("controller", kind=kind)
        .replace("run", steps=steps)
    )


def processes_with(marker: str) -> list[int]:
    """PIDs of live processes whose command line contains ``marker``."""
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit() or int(entry) == os.getpid():
            continue
        try:
            cmdline = Path(f"/proc/{entry}/cmdline").read_bytes().replace(b"\0", b" ")
            state = Path(f"/proc/{entry}/stat").read_text().split(")")[-1].split()[0]
        except OSError:
            continue
        if marker.encode() in cmdline and state != "Z":
            found.append(int(entry))
    return found


def kill_all(pids) -> None:
    for pid in pids:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def stop_processes(procs) -> None:
    """SIGTERM every live one, then SIGKILL what is still there after 10 s; reap all."""
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    for p in procs:
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def command_line(pid: int) -> list[bytes]:
    """The words of a process's command line (a forked node's is its title, one string with
    spaces: orchestrator/swarm/launcher.py)."""
    return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").split()


def router_port(pids) -> int:
    """The router port in the command line of the first of ``pids`` that names one."""
    for pid in pids:
        cmd = command_line(pid)
        for flag in (b"--connect", b"--listen"):
            if flag in cmd:
                return int(cmd[cmd.index(flag) + 1].rsplit(b":", 1)[1])
    raise AssertionError("no process names a router endpoint")


def wait_for_step(port: int, step: int, timeout_s: float = 60.0, auth=None, run="*") -> None:
    """Until a truth of ``step`` or later passes the router on ``port`` (of ``run``: any by
    default); ``auth``: the client config entries of a user (a secured router)."""
    with zenoh.open(client_config(f"tcp/127.0.0.1:{port}", auth)) as session:
        bus = Bus(session)
        bus.subscribe(f"ringmpc/{run}/truth", "truth")
        until = time.monotonic() + timeout_s
        try:
            while time.monotonic() < until:
                event = next_event(bus, 0.5)
                if event is not None and bus.decode(event[2], Truth, "truth").step >= step:
                    return
            raise AssertionError(f"no step {step} within {timeout_s} s")
        finally:
            bus.close(0.0)


def port_open(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.5)
        return s.connect_ex(("127.0.0.1", port)) == 0


@pytest.mark.swarm
@pytest.mark.parametrize("kind", ["dmpc-is", "fd-mpc", "centmpc", "dmpc-coop"])
def test_swarm_equals_the_in_process_run(tmp_path, kind):
    scenario = small(kind)
    if kind == "dmpc-coop":  # with the drift prediction (at work from step 2 here) and a
        # tolerance that ends the first two steps' exchanges after 3 for the satellites far
        # from the gap, the rest after 10: agents that stop at different rounds in one step.
        # The default (10 exchanges, no prediction) flies in tests/test_agent_host.py and
        # tests/test_secure_swarm.py
        scenario = small(kind, steps=12, sats=16, ids=(2,))
        scenario = scenario.replace("controller", coop_drift=0.6, tolerance=1e-4)
    expected = run_in_process(scenario)
    # one controller with the viewer attached (an observer changes nothing), two without
    viewer = "save" if kind == "dmpc-is" else "none"
    result = run_swarm(scenario, tmp_path / kind, SwarmOptions(viewer=viewer))
    try:
        assert result["complete"] is True
        router = result["messaging"]["routers"]["router"]  # the router reports no stats itself
        # /proc counts CPU in 10 ms ticks: a router that forwarded CentMPC's few messages for
        # a second can read 0; its memory is always there
        assert router["cpu_s"] >= 0 and router["max_rss_mb"] > 10
        for name, usage in [("router", router), *result["messaging"]["nodes"].items()]:
            # forked from the server, a node shares its imports (and the exec'ed viewer its
            # libraries' pages): PSS well below RSS
            assert 1 < usage["pss_mb"] < usage["max_rss_mb"], (name, usage)
            if name != "router":  # a node's main loop is one of its threads
                assert 0 < usage["cpu_main_thread_s"] <= usage["cpu_s"], (name, usage)
        # no shared-memory segments mapped for every client (Zenoh's default): ~150 MiB here
        assert router["pss_mb"] < 80, router

        got, meta = load_traces(tmp_path / kind / "swarm_traces.npz")
        assert meta["steps_completed"] == scenario.run.steps
        np.testing.assert_allclose(
            got.eci_m[-1][:, :3], expected.traces.eci_m[-1][:, :3], rtol=0, atol=1e-9
        )
        np.testing.assert_allclose(
            got.accel_rtn_m_s2, expected.traces.accel_rtn_m_s2, rtol=0, atol=1e-15
        )
        ref = json.loads(json.dumps(_metrics(expected)))
        for name in ("mean", "max"):
            assert result["position_error_km"][name] == pytest.approx(ref["pe"][name], rel=1e-9)
        assert result["total_input"] == pytest.approx(ref["total_input"], rel=1e-9)
        assert result["delta_v_m_s"] == pytest.approx(ref["delta_v"], rel=1e-9)
        msg = result["messaging"]
        assert msg["deadline_misses"] == 0 and msg["rejected"] == 0
        assert msg["router_processes"] == 1
        # start-up from the launch: the fork server and the router, then the nodes
        phases = msg["startup_phases_s"]
        assert phases["server_and_router"] > 0 and phases["nodes"] > 0, phases
        assert msg["startup_s"] == pytest.approx(sum(phases.values()), rel=1e-9)
        assert msg["startup_s"] < msg["swarm_wall_time_s"]
        assert msg["nodes_reported"] == msg["processes"] - 1, "every node but the router"
        agents = [v for k, v in msg["nodes"].items() if k.startswith("agent")]
        if kind == "fd-mpc":  # no inter-satellite links: only sensing, commands, truth
            assert all(a["messages_sent"] == scenario.run.steps for a in agents)
        if kind == "dmpc-coop":  # a command and a round publication an exchange
            k, rounds = scenario.controller.iterations, got.rounds
            np.testing.assert_array_equal(rounds, expected.traces.rounds)
            np.testing.assert_array_equal(got.residual_rad, expected.traces.residual_rad)
            assert rounds[:2].min() == 3 and rounds.max() == k, "stopped early, and not"
            assert result["coop"] == ref["coop"]
            for col, sat in enumerate(got.ids):
                if sat in scenario.deorbited_ids():
                    continue
                stats = msg["nodes"][f"agent-{sat}"]
                assert stats["messages_sent"] == scenario.run.steps + rounds[:, col].sum()
                assert stats["rounds_per_step"]["max"] == rounds[:, col].max()
            assert all(a["round_messages_missing"] == 0 for a in agents)
        if kind == "dmpc-is":  # one command and one plan publication a step, whatever p is
            assert all(a["messages_sent"] == 2 * scenario.run.steps for a in agents)
            assert all(a["plan_wait_ms"]["max"] >= a["plan_wait_ms"]["median"] >= 0 for a in agents)
        # the plant's phases make up each step's wall; its puts are part of the wait
        phases, publish = np.asarray(meta["phase_s"]), np.asarray(meta["publish_s"])
        assert phases.shape == (scenario.run.steps, 3) and (phases >= 0).all()
        np.testing.assert_allclose(phases.sum(axis=1), meta["step_wall_s"], rtol=1e-12)
        assert (0 < publish).all() and (publish <= phases[:, 1]).all()
        split = msg["step_phases_ms"]
        assert split["plant_integrate"]["median"] > 0 and split["agents_decide"]["median"] > 0
        assert split["agents_decide_total"]["median"] >= split["agents_decide"]["median"]
    finally:
        kill_all(processes_with(result["messaging"]["run_id"]))
    assert not processes_with(result["messaging"]["run_id"])


def _metrics(out):
    from ringmpc.orchestrator.sim.results import summarize

    s = summarize(out)
    return {
        "pe": s["position_error_km"],
        "total_input": s["total_input"],
        "delta_v": s["delta_v_m_s"],
        "coop": s.get("coop"),
    }


@pytest.mark.swarm
def test_an_agent_that_never_answers_makes_the_plant_hit_its_deadline(tmp_path):
    scenario = small("dmpc-is", steps=5, sats=6, ids=(4,))
    options = SwarmOptions(
        deadline_s=0.5,
        plan_wait_s=0.3,
        agent_program={3: ["-m", "tests.silent_agent", "2"]},
        viewer="none",
    )
    result = run_swarm(scenario, tmp_path / "run", options)
    run_id = result["messaging"]["run_id"]
    try:
        msg = result["messaging"]
        assert result["complete"] is True
        assert msg["deadline_misses"] == 3
        assert msg["deadline_misses_per_sat"] == {"0": 0, "1": 0, "2": 0, "3": 3, "5": 0}
        from ringmpc.orchestrator.sim.results import read_traces

        tr = read_traces(tmp_path / "run" / "traces.csv")
        silent = (tr["sat"] == 3) & (tr["step"] >= 2) & (tr["step"] < 5)
        assert set(tr["qp_path"][silent]) == {"missing"}
        assert np.all(tr["a_rho_m_s2"][silent] == 0) and np.all(tr["a_t_m_s2"][silent] == 0)
        # its neighbors waited for its plan, then did without
        assert msg["nodes"]["agent-2"]["plan_timeouts"] >= 1
    finally:
        kill_all(processes_with(run_id))


@pytest.mark.swarm
def test_a_live_agent_that_never_answers_costs_the_deadline_only_until_it_is_quiet(tmp_path):
    """A live token with nothing behind it (a forged one, a node whose receiving thread
    died): the plant waits the deadline QUIET_AFTER_MISSES times, then a tenth of it."""
    from ringmpc.plant.protocol import QUIET_AFTER_MISSES
    from ringmpc.plant.trace_file import load_traces

    steps, silent_from = 40, 2
    scenario = small("dmpc-is", steps=steps, sats=6, ids=(4,))
    options = SwarmOptions(
        deadline_s=0.5, plan_wait_s=0.3, viewer="none",
        agent_program={3: ["-m", "tests.silent_agent", str(silent_from)]},
    )  # fmt: skip
    result = run_swarm(scenario, tmp_path / "run", options)
    kill_all(processes_with(result["messaging"]["run_id"]))
    assert result["messaging"]["deadline_misses_per_sat"]["3"] == steps - silent_from
    assert result["faults"]["quiet_agents"] == 1
    assert result["status"] == "complete-degraded"  # not "complete": its misses are counted
    _, meta = load_traces(tmp_path / "run" / "swarm_traces.npz")
    walls = np.asarray(meta["step_wall_s"])
    loud = walls[silent_from : silent_from + QUIET_AFTER_MISSES]
    quiet = walls[silent_from + QUIET_AFTER_MISSES + 1 :]
    assert loud.min() >= 0.45, loud  # the deadline, each
    assert np.median(quiet) < 0.15, quiet  # a tenth of it (and a poll)


def test_a_bus_waits_at_its_close_only_for_a_recent_put():
    """close() gives the last put LINGER_S to leave (a session closed right after a put can
    lose it); a bus that put nothing, or nothing for that long, closes at once."""
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    with zenoh.open(router_config(endpoint)) as session:
        bus = Bus(session)
        assert bus.linger_left_s(time.monotonic()) == 0.0
        before = time.monotonic()
        bus.put("ringmpc-test/linger", RunControl(step=0, action="stop"))
        after = time.monotonic()
        assert LINGER_S - (after - before) <= bus.linger_left_s(after) <= LINGER_S
        assert bus.linger_left_s(after + LINGER_S / 2) <= LINGER_S / 2
        assert bus.linger_left_s(after + LINGER_S) == 0.0
        t0 = time.monotonic()
        bus.close()
        assert time.monotonic() - t0 >= bus.linger_left_s(t0)  # it waited what was left


@pytest.mark.swarm
def test_the_plant_starts_only_when_every_agent_is_ready(tmp_path):
    scenario = small("fd-mpc", steps=3, sats=3, ids=())
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    swarm = Swarm(scenario, tmp_path, SwarmOptions())
    swarm.nodes.write_configs()
    procs: list[subprocess.Popen] = []
    with zenoh.open(router_config(endpoint)) as router:
        bus = Bus(router)
        try:
            bus.subscribe(keys.truth(swarm.run_id), "truth")
            spawn = lambda args: procs.append(  # noqa: E731
                subprocess.Popen([sys.executable, *args], cwd=ROOT, stdout=subprocess.DEVNULL)
            )
            spawn(swarm.nodes.plant_args(endpoint))
            agents = swarm.nodes.controller_args(endpoint)
            spawn(agents["agent-0"])
            spawn(agents["agent-1"])
            assert next_event(bus, 3.0) is None, "no step may start while agent 2 is missing"
            spawn(agents["agent-2"])
            tag, _key, data = next_event(bus, 60.0)
            truth = bus.decode(data, Truth, "truth")
            assert tag == "truth" and truth.step == 0 and truth.ids == (0, 1, 2)
            assert procs[0].wait(60) == 0, "the plant completes once everyone is there"
        finally:
            stop_processes(procs)
            bus.close()


@pytest.mark.swarm
def test_sigterm_of_the_orchestrator_leaves_no_process_behind(tmp_path):
    out = tmp_path / "run"
    orch = subprocess.Popen(
        [sys.executable, "-m", "ringmpc.orchestrator", "swarm", "--sats", "8", "--deorbit", "2",
         "--steps", "400", "--out", str(out)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True,
    )  # fmt: skip
    marker = f"--run r{orch.pid}-"
    try:
        until = time.monotonic() + 60
        while time.monotonic() < until and len(processes_with(marker)) < 9:
            time.sleep(0.1)
        children = processes_with(marker)
        assert len(children) == 9, "the router, the plant, 6 agents and the viewer are up"
        port = router_port(children)
        wait_for_step(port, 3)  # let it step a while
        orch.send_signal(signal.SIGTERM)
        _stdout, stderr = orch.communicate(timeout=60)
        assert orch.returncode == 143, "128 + SIGTERM"
        assert not processes_with(marker), "every child is stopped and reaped"
        assert not port_open(port), "the router's port is closed"
        result = json.loads((out / "result.json").read_text())
        assert result["complete"] is False
        assert 0 < result["messaging"]["steps_completed"] < 400
        assert result["steps"] == result["messaging"]["steps_completed"]
        assert (out / "traces.csv").exists()
    finally:
        if orch.poll() is None:
            orch.kill()
            orch.communicate()
        kill_all(processes_with(marker))


def test_the_agents_inputs_never_contain_the_number_of_satellites(tmp_path):
    scenario = small("dmpc-is", sats=11, ids=(3,))
    swarm = Swarm(scenario, tmp_path, SwarmOptions())
    swarm.nodes.write_configs()
    for name, args in swarm.nodes.controller_args("tcp/127.0.0.1:1").items():
        flags = {a for a in args if a.startswith("--")}
        assert flags == {"--sat", "--run", "--connect", "--config"}, name
        assert "11" not in args  # ids run 0..10: the ring size appears nowhere
        config = json.loads(Path(args[args.index("--config") + 1]).read_text())
    assert set(config) == {
        "kind",
        "neighbors",
        "params",
        "plan_wait_s",
        "exchange",
        "faults",
        "plans",
        "coop",
        "options",
        "onboard",
    }
    assert set(config["params"]) == set(MpcParams.__dataclass_fields__)
    # the forces modelled on board: the nominal craft, rows only for satellites a user listed
    assert config["onboard"]["forces"] == [] and config["onboard"]["craft_rows"] == []
    assert set(config["plans"]) == {
        "max_plan_age",
        "stale_plans",
        "extrapolate_steps",
        "trend_steps",
    }
    values = json.dumps(config)
    assert "11" not in json.loads(values).values() and "satellites" not in values
    assert build(scenario).world.satellites == 11, "only the plant knows the ring"


@pytest.mark.swarm
def test_swarm_through_an_external_router_equals_the_embedded_one(tmp_path):
    scenario = small("fd-mpc", steps=5, sats=6, ids=(1,))
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    with zenoh.open(router_config(endpoint)):
        external = run_swarm(
            scenario, tmp_path / "external", SwarmOptions(connect=endpoint, viewer="none")
        )
    embedded = run_swarm(scenario, tmp_path / "embedded", SwarmOptions(viewer="none"))
    for result in (external, embedded):
        kill_all(processes_with(result["messaging"]["run_id"]))
    assert external["complete"] and embedded["complete"]
    assert external["position_error_km"] == embedded["position_error_km"]
    assert external["total_input"] == embedded["total_input"]
    assert not port_open(int(endpoint.rsplit(":", 1)[1]))


@pytest.mark.swarm
def test_a_profiled_swarm_writes_each_node_s_profile_and_flies_as_before(tmp_path, monkeypatch):
    """RINGMPC_PROFILE_DIR (benchmarks/bench_swarm.py --profile): every node runs under
    cProfile and leaves a readable profile of its main loop; the flight is the run's."""
    import pstats

    from ringmpc.orchestrator.swarm.launcher import PROFILE_ENV

    scenario = small("dmpc-is", steps=5, sats=5, ids=(2,))
    folder = tmp_path / "profiles"
    folder.mkdir()
    monkeypatch.setenv(PROFILE_ENV, str(folder))
    result = run_swarm(scenario, tmp_path / "swarm", SwarmOptions(viewer="none"))
    assert result["complete"] is True
    expected = run_in_process(scenario).traces
    got, _ = load_traces(tmp_path / "swarm" / "swarm_traces.npz")
    np.testing.assert_allclose(got.eci_m, expected.eci_m, rtol=0, atol=1e-9)
    kinds = sorted(p.name.rsplit("-", 1)[0] for p in folder.glob("*.prof"))
    nodes = ["ringmpc.orchestrator.swarm.router_node", "ringmpc.plant"]
    assert kinds == ["ringmpc.agents"] * 4 + nodes, kinds
    for path in folder.glob("ringmpc.agents-*.prof"):
        names = {name for _, _, name in pstats.Stats(str(path)).stats}
        assert "decide" in names and "put" in names, path
