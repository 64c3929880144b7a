"""Scheduled agent crashes (SIGKILL, optional restart) and mid-run deorbits: in-process and
swarm, counted in the faults section; and a SIGTERM of the orchestrator during a faulty run."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import pytest

from ringmpc.orchestrator.scenario import Scenario, ScenarioError, build
from ringmpc.orchestrator.sim.metrics import position_error_km
from ringmpc.orchestrator.sim.results import summarize
from ringmpc.orchestrator.sim.runner import make_plant, run_in_process
from ringmpc.orchestrator.swarm.supervisor import Swarm, SwarmOptions, run_swarm
from ringmpc.plant.record import PATH_CODES
from tests.cli_main import ringmpc_in_process as ringmpc
from tests.swarm_equal import TRACES, assert_traces_equal
from tests.test_faults import faulty
from tests.test_swarm import (
    ROOT,
    kill_all,
    port_open,
    processes_with,
    router_port,
    wait_for_step,
)

MISSING = PATH_CODES["missing"]


def scheduled(steps=20, sats=8, ids=(3,), kind="dmpc-is", **faults) -> Scenario:
    return faulty(kind, steps, sats, ids, **faults)


def test_a_crashed_agent_leaves_its_satellite_uncontrolled_until_its_restart():
    out = run_in_process(scheduled(crashes=[[5, 4, 9], [1, 6]]))
    tr = out.traces
    c5, c1 = tr.ids.index(5), tr.ids.index(1)
    assert (tr.qp_path[4:9, c5] == MISSING).all() and (tr.accel_rtn_m_s2[4:9, c5] == 0).all()
    assert (tr.qp_path[:4, c5] != MISSING).all() and (tr.qp_path[9:, c5] != MISSING).all()
    assert (tr.qp_path[6:, c1] == MISSING).all(), "no restart: uncontrolled to the end"
    # the restarted agent starts with no plans: at its first step every neighbor is sensed
    assert tr.plans_missing[9, c5] == 2 and tr.plans_missing[10, c5] == 0
    counts = summarize(out)["faults"]["per_sat"]
    assert counts["5"]["crashes"] == 1 and counts["5"]["restarts"] == 1
    assert counts["1"]["crashes"] == 1 and counts["1"]["restarts"] == 0


def test_a_mid_run_deorbit_takes_the_satellite_out_of_the_ring_and_the_metrics():
    scenario = scheduled(steps=30, deorbits=[[6, 12]])
    out = run_in_process(scenario)
    tr, col = out.traces, out.traces.ids.index(6)
    assert tr.active[:12, col].all() and not tr.active[12:, col].any()
    assert (tr.qp_path[12:, col] == MISSING).all()
    result = summarize(out)
    assert 6 not in result["survivors"] and result["deorbited"] == [3, 6]
    assert result["deorbited_mid_run"] == [[6, 12]]
    ring = tr.active[-1]
    expected = position_error_km(
        tr.eci_m[-1][ring, :3], tr.cyl[-1][ring, 1], build(scenario).reference.radius_m
    )
    assert result["position_error_km"] == expected
    plant = make_plant(scenario)
    plant.deorbit(6)
    seen = plant.sensing_from(plant.cylindrical(), 1)
    assert 6 not in seen and all(6 not in s for s in seen.values()), "nobody senses it"
    # the six left re-space: the spacing error of the ring shrinks after the deorbit
    before = position_error_km(tr.eci_m[12][ring, :3], tr.cyl[12][ring, 1], 6.878e6)["max"]
    assert result["position_error_km"]["max"] < before


@pytest.mark.swarm
def test_swarm_equals_the_in_process_run_with_crash_restart_and_deorbit(tmp_path):
    scenario = scheduled(crashes=[[5, 4, 9], [1, 6]], deorbits=[[6, 12]], link_drop=0.2)
    expected = run_in_process(scenario)
    result = run_swarm(scenario, tmp_path / "swarm", SwarmOptions(viewer="none"))
    kill_all(processes_with(result["messaging"]["run_id"]))
    assert result["complete"]
    _, meta = assert_traces_equal(tmp_path / "swarm", expected.traces, TRACES + ("active",))
    # A SIGKILLed process takes its own counters with it; everyone else's match exactly.
    want = summarize(expected)["faults"]["per_sat"]
    for sat, row in result["faults"]["per_sat"].items():
        if sat not in ("1", "5"):
            assert row == want[sat], sat
    assert result["faults"]["total"]["crashes"] == 2
    assert result["faults"]["total"]["restarts"] == 1
    assert result["messaging"]["deadline_misses"] == 0, "a crashed agent is not waited for"
    assert meta["counters"]["claims"] == 1
    log = (tmp_path / "swarm" / "logs" / "agent-5-restarted.log").read_text()
    assert "claimed satellite 5" in log, "the new process re-claims the orphaned satellite"
    assert result["messaging"]["nodes"]["agent-6"]["steps"] == 12, "left when deorbited"


@pytest.mark.parametrize(
    ("faults", "named"),
    [
        ({"crashes": [[3, 5]]}, "faults.crashes"),  # 3 was deorbited at t = 0
        ({"crashes": [[5, 25]]}, "faults.crashes"),  # past the end
        ({"crashes": [[5, 8, 8]]}, "faults.crashes"),  # restart not after the crash
        ({"crashes": [[5, 8], [5, 10]]}, "faults.crashes"),  # twice
        ({"deorbits": [[5, 0]]}, "faults.deorbits"),  # at t = 0 use ring.deorbit_ids
        ({"deorbits": [[9, 4]]}, "faults.deorbits"),
        ({"deorbits": [[i, 4] for i in (0, 1, 2, 4, 5, 6)]}, "faults.deorbits"),
        ({"router_restarts": [0]}, "faults.router_restarts"),
        ({"crashes": [[5, 8, 12]], "deorbits": [[5, 10]]}, "faults.crashes"),  # not both
    ],
)
def test_bad_event_schedules_name_the_field(faults, named):
    with pytest.raises(ScenarioError, match=named):
        scheduled(**faults)


def test_crashes_need_local_agents():
    with pytest.raises(ScenarioError, match="faults.crashes"):
        scheduled(kind="centmpc", crashes=[[5, 4]])


@pytest.mark.parametrize(
    ("flags", "named"),
    [
        (["--crash", "5"], "--crash"),
        (["--crash", "5@x"], "--crash"),
        (["--deorbit-at", "5"], "--deorbit-at"),
        (["--sats", "8", "--deorbit-ids", "3", "--crash", "3@4"], "--crash"),
        (["--link-cut", "1,2,3"], "--link-cut"),
        (["--link-cut", "1,1,3,4"], "--link-cut"),
        (["--partition", "1,2"], "--partition"),
    ],
)
def test_bad_event_flags_exit_2_naming_the_flag(tmp_path, flags, named):
    out = tmp_path / "never"
    proc = ringmpc("run", *flags, "--steps", "20", "--out", str(out))
    err = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(err) == 1 and named in err[0], proc.stderr
    assert not out.exists()


@pytest.mark.swarm
def test_sigterm_during_a_faulty_run_leaves_no_process_and_flushes_partial_results(tmp_path):
    out = tmp_path / "run"
    orch = subprocess.Popen(
        [sys.executable, "-m", "ringmpc.orchestrator", "swarm", "--sats", "8", "--deorbit", "2",
         "--steps", "5000", "--link-drop", "0.3", "--crash", "4@3:6", "--viewer", "none",
         "--out", str(out)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True,
    )  # fmt: skip
    marker = f"--run r{orch.pid}-"
    try:
        until = time.monotonic() + 90
        restarted = out / "logs" / "agent-4-restarted.log"
        while time.monotonic() < until and "claimed" not in _text(restarted):
            time.sleep(0.1)
        children = processes_with(marker)
        assert children, "the swarm is running"
        port = router_port(children)
        wait_for_step(port, 8)  # the restarted agent answers (from step 6) and the run steps on
        orch.send_signal(signal.SIGTERM)
        _stdout, stderr = orch.communicate(timeout=60)
        assert orch.returncode == 143, stderr.decode()
        assert not processes_with(marker), "every child, the restarted one too, is reaped"
        assert not port_open(port)
        result = json.loads((out / "result.json").read_text())
        assert result["complete"] is False and result["interrupted_by"] == "SIGTERM"
        assert 6 < result["messaging"]["steps_completed"] < 5000
        assert result["faults"]["total"]["crashes"] == 1
        assert result["faults"]["total"]["restarts"] == 1
        assert result["faults"]["total"]["dropped"] > 0
        assert (out / "traces.csv").exists()
    finally:
        if orch.poll() is None:
            orch.kill()
            orch.communicate()
        kill_all(processes_with(marker))


def _text(path) -> str:
    try:
        return path.read_text()
    except OSError:
        return ""


@pytest.mark.swarm
def test_a_router_restart_mid_run_loses_nothing(tmp_path):
    """SIGKILL the router twice (plus a crash): the clients reconnect, the plant asks again
    for the step in flight, and the run equals the in-process one bit for bit."""
    scenario = scheduled(steps=24, link_drop=0.2, router_restarts=[5, 15], crashes=[[1, 9, 12]])
    expected = run_in_process(scenario)
    result = run_swarm(scenario, tmp_path / "swarm", SwarmOptions(viewer="none"))
    run_id = result["messaging"]["run_id"]
    try:
        assert result["complete"], result["messaging"]["status"]
        assert_traces_equal(tmp_path / "swarm", expected.traces)
        faults = result["faults"]
        assert faults["router_restarts"] == 2
        assert faults["plant_asked_again"] >= 1, "the step in flight was published again"
        assert faults["total"]["crashes"] == 1 and faults["total"]["restarts"] == 1
        assert faults["total"]["deadline_misses"] == 0
        assert result["messaging"]["plan_timeouts"] == 0, "no plan was given up for lost"
        logs = sorted(p.name for p in (tmp_path / "swarm" / "logs").glob("router*.log"))
        assert logs == ["router-1.log", "router-2.log", "router.log"]
    finally:
        assert not processes_with(run_id), "every process is stopped, the routers too"
        kill_all(processes_with(run_id))
    port = int(result["messaging"]["endpoint"].rsplit(":", 1)[1])
    assert not port_open(port)


@pytest.mark.swarm
@pytest.mark.parametrize("secure", [False, True])
def test_a_crash_at_a_router_restart_is_still_a_crash_and_a_restart(tmp_path, secure):
    """The dead agent's token loss falls within the grace period of the router outage one
    step later: only its incarnation in the token key tells the new agent from the old one's
    return. (A crash at the very step of a router restart may also lose the dead agent's last
    plan in the dying router's queues: a genuine double fault, counted as a shifted plan, and
    the one case where the swarm may differ from the in-process run.)"""
    scenario = scheduled(steps=16, router_restarts=[6], crashes=[[1, 5, 9]])
    expected = run_in_process(scenario)
    options = SwarmOptions(viewer="none", secure=secure, ready_s=20.0)
    result = run_swarm(scenario, tmp_path / "swarm", options)
    kill_all(processes_with(result["messaging"]["run_id"]))
    assert result["complete"] and result["faults"]["restarts_missed"] == 0
    assert result["faults"]["total"]["restarts"] == 1
    assert result["messaging"]["deadline_misses"] == 0
    assert_traces_equal(tmp_path / "swarm", expected.traces)


def test_nothing_is_injected_once_the_swarm_is_stopping(tmp_path):
    swarm = Swarm(scheduled(crashes=[[5, 4, 9]], router_restarts=[4]), tmp_path, SwarmOptions())
    swarm.close()
    swarm.on_step(4)  # a truth still queued after the stop
    assert list(swarm.children) == [] and swarm.router_restarts == 0
