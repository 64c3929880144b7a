"""Link faults: the seeded model, plan memory and degradation, and run == swarm under faults."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ringmpc.agents.plans import PlanMemory, PlanSettings, shift_plan
from ringmpc.messages.links import LinkFaults
from ringmpc.messages.typed import from_jsonable, to_jsonable
from ringmpc.orchestrator.scenario import Scenario, ScenarioError
from ringmpc.orchestrator.sim.metrics import equal_spacing_error_rad
from ringmpc.orchestrator.sim.runner import run_in_process
from ringmpc.orchestrator.swarm.supervisor import SwarmOptions, run_swarm
from ringmpc.plant.trace_file import load_traces
from tests.swarm_equal import assert_traces_equal
from tests.test_swarm import kill_all, processes_with


def test_drops_are_deterministic_and_happen_at_the_configured_rate():
    faults = LinkFaults(seed=7, drop=0.3)
    draws = [faults.dropped(s, r, k) for s in range(10) for r in range(10) for k in range(200)]
    again = [faults.dropped(s, r, k) for s in range(10) for r in range(10) for k in range(200)]
    assert draws == again
    rate, n = np.mean(draws), len(draws)
    assert abs(rate - 0.3) < 4 * np.sqrt(0.3 * 0.7 / n)
    other_seed = [
        LinkFaults(seed=8, drop=0.3).dropped(s, 0, k) for s in range(10) for k in range(50)
    ]
    assert other_seed != draws[: len(other_seed)]


def test_cuts_and_partitions_act_only_in_their_window_and_direction():
    faults = LinkFaults(cuts=((1, 2, 5, 7),), partitions=((10, 12, 3, 4),))
    assert [faults.dropped(1, 2, k) for k in (4, 5, 7, 8)] == [False, True, True, False]
    assert not faults.dropped(2, 1, 6), "a cut is directed"
    assert faults.dropped(3, 5, 11) and faults.dropped(5, 4, 10)
    assert not faults.dropped(3, 4, 11), "inside one side of a partition links work"
    assert not faults.dropped(3, 5, 13)
    assert from_jsonable(LinkFaults, json.loads(json.dumps(to_jsonable(faults))), "f") == faults


def test_plan_memory_applies_delay_shift_and_age_limit():
    plan = np.arange(5 * 6, dtype=float).reshape(5, 6)
    memory = PlanMemory(PlanSettings(max_plan_age=2), delay_steps=1)
    memory.receive(9, 3, plan)
    assert memory.usable(4, [9]) == ({}, set()), "made at 3, delayed 1: due at step 5"
    plans, stale = memory.usable(5, [9])
    np.testing.assert_array_equal(plans[9], shift_plan(plan, 1))
    assert stale == set()
    plans, stale = memory.usable(7, [9])
    np.testing.assert_array_equal(plans[9], shift_plan(plan, 3))
    assert stale == {9}
    assert memory.usable(8, [9]) == ({}, set()), "three steps past due is too old"
    np.testing.assert_array_equal(shift_plan(plan, 2)[-3:], np.repeat(plan[-1:], 3, axis=0))


def faulty(kind="dmpc-is", steps=20, sats=8, ids=(2, 5), **faults) -> Scenario:
    return (
        Scenario()
        .replace("ring", satellites=sats, deorbit_ids=list(ids), deorbit=len(ids))
        .replace("controller", kind=kind)
        .replace("run", steps=steps)
        .replace("faults", **faults)
    )


def fly_both(scenario: Scenario, tmp_path):
    """Fly the scenario in process and as a swarm; assert the same truth and commands;
    return (the in-process output, the swarm's result, the swarm's traces)."""
    expected = run_in_process(scenario)
    result = run_swarm(scenario, tmp_path / "swarm", SwarmOptions(viewer="none"))
    kill_all(processes_with(result["messaging"]["run_id"]))
    got, _ = assert_traces_equal(tmp_path / "swarm", expected.traces)
    return expected, result, got


def swarm_equals_run(scenario: Scenario, tmp_path) -> dict:
    """``fly_both``, and the same fault counts; return the swarm's fault totals."""
    from ringmpc.orchestrator.sim.results import summarize

    expected, result, _got = fly_both(scenario, tmp_path)
    assert result["faults"]["total"] == summarize(expected)["faults"]["total"]
    return result["faults"]["total"]


@pytest.mark.swarm
def test_run_and_swarm_agree_under_link_faults(tmp_path):
    scenario = faulty(
        link_drop=0.3, link_delay_steps=1, link_cuts=[[0, 1, 3, 9]], partitions=[[5, 8, 6, 7]]
    )
    total = swarm_equals_run(scenario, tmp_path)
    assert total["dropped"] > 0 and total["delayed"] > 0 and total["plan_shifted"] > 0


@pytest.mark.swarm
def test_dmpc_coop_rounds_under_link_faults_are_the_same_in_run_and_swarm(tmp_path):
    scenario = faulty(
        kind="dmpc-coop", link_drop=0.3, link_cuts=[[0, 1, 3, 9]], partitions=[[5, 8, 6, 7]]
    ).replace("controller", iterations=4)
    expected = run_in_process(scenario)
    result = run_swarm(scenario, tmp_path / "swarm", SwarmOptions(viewer="none"))
    kill_all(processes_with(result["messaging"]["run_id"]))
    assert_traces_equal(tmp_path / "swarm", expected.traces)
    assert result["faults"]["total"]["dropped"] > 0
    msg = result["messaging"]
    assert msg["deadline_misses"] == 0
    agents = [c for name, c in msg["nodes"].items() if name.startswith("agent")]
    assert all(a["round_messages_missing"] == 0 for a in agents), "drops are not waited for"
    clean = run_in_process(scenario.replace("faults", link_drop=0.0, link_cuts=[], partitions=[]))
    assert not np.array_equal(clean.traces.accel_rtn_m_s2, expected.traces.accel_rtn_m_s2)


@pytest.mark.swarm
@pytest.mark.parametrize("crash", [[3, 2], [3, 2, 5]], ids=["for-good", "restart-at-5"])
def test_a_dmpc_coop_crash_is_the_same_in_run_and_swarm(tmp_path, crash):
    """Satellite 3's agent dies at step 2: its neighbors expect none of its rounds while it
    is down, in the swarm as in process, and wait for nothing. A restarted agent is up from
    the crash step; its token says it answers from step 5, and from then on it is waited for
    again."""
    scenario = faulty(kind="dmpc-coop", steps=10, crashes=[crash])
    _expected, result, got = fly_both(scenario.replace("controller", iterations=4), tmp_path)
    msg = result["messaging"]
    agents = {name: c for name, c in msg["nodes"].items() if name.startswith("agent")}
    others = {name: c for name, c in agents.items() if not name.startswith("agent-3")}
    assert all(c["steps"] == 10 for c in others.values())
    assert all(c["round_messages_missing"] == 0 for c in agents.values()), "nothing waited for"
    assert msg["deadline_misses"] == 0 and result["faults"]["total"]["crashes"] == 1
    col = got.ids.index(3)
    down = slice(2, crash[2] if len(crash) == 3 else 10)
    assert (got.rounds[down, col] == 0).all() and (got.rounds[:2, col] == 4).all()
    if len(crash) == 3:
        assert (got.rounds[5:, col] == 4).all(), "the new agent iterates with the others"


def early_stopping_under_loss(sats: int, seed: int) -> Scenario:
    """dmpc-coop with a loose tolerance on a ring at rest under 50 % loss: most agents settle
    after a few exchanges, and their last updates are often lost."""
    ring = faulty(kind="dmpc-coop", steps=12, sats=sats, ids=(), link_drop=0.5, seed=seed)
    return ring.replace("controller", coop_drift=0.6, tolerance=1e-3)


@pytest.mark.swarm
def test_a_last_update_a_neighbor_would_not_hear_is_not_the_last(tmp_path):
    """A satellite the tolerance lets stop, whose last message a neighbor still iterating
    loses, goes on one more round: else that neighbor would wait for a round that never
    comes (the swarm for its plan wait, 10 s a time). The run and the swarm agree, and the
    swarm waits for nothing."""
    expected, result, got = fly_both(early_stopping_under_loss(8, seed=0), tmp_path)
    np.testing.assert_array_equal(got.rounds, expected.traces.rounds)
    msg = result["messaging"]
    agents = [c for name, c in msg["nodes"].items() if name.startswith("agent")]
    assert sum(a["finals_reopened"] for a in agents) > 0
    assert all(a["round_messages_missing"] == 0 for a in agents), "a round was waited for"
    assert msg["deadline_misses"] == 0
    assert (expected.traces.rounds < 10).mean() > 0.3, "many decisions stopped early"


@pytest.mark.parametrize("sats, seed", [(8, 2), (6, 7)])
def test_a_round_whose_messages_are_all_lost_does_not_end_the_in_process_step(sats, seed):
    """The last satellite still iterating loses both of a round's messages: it published
    nothing, but the in-process run still lets it finish the step (these two once stalled)."""
    out = run_in_process(early_stopping_under_loss(sats, seed))
    decided = out.traces.rounds[:, out.traces.active[:-1].all(axis=0)]
    assert out.traces.steps == 12 and (decided >= 3).all() and (decided <= 10).all()


@pytest.mark.swarm
def test_dmpc_is_with_30_percent_link_drop_completes_and_converges(tmp_path):
    scenario = faulty(steps=48, sats=16, ids=(5,), link_drop=0.3)
    result = run_swarm(scenario, tmp_path / "swarm", SwarmOptions(viewer="none"))
    kill_all(processes_with(result["messaging"]["run_id"]))
    assert result["complete"]
    got, _ = load_traces(tmp_path / "swarm" / "swarm_traces.npz")
    err = np.degrees(np.max(np.abs(equal_spacing_error_rad(got.cyl[:, :, 1])), axis=1))
    assert err[-1] < 0.7 * err[0], f"{err[0]:.2f} deg -> {err[-1]:.2f} deg"
    assert result["faults"]["total"]["dropped"] > 0
    assert result["messaging"]["plan_timeouts"] == 0, "dropped plans are not waited for"


@pytest.mark.parametrize(
    ("faults", "named"),
    [
        ({"link_drop": 1.5}, "faults.link_drop"),
        ({"link_delay_steps": -1}, "faults.link_delay_steps"),
        ({"link_cuts": [[0, 0, 1, 2]]}, "faults.link_cuts"),
        ({"link_cuts": [[0, 1, 5, 2]]}, "faults.link_cuts"),
        ({"link_cuts": [[0, 99, 1, 2]]}, "faults.link_cuts"),
        ({"partitions": [[1, 2]]}, "faults.partitions"),
        ({"max_plan_age": -1}, "faults.max_plan_age"),
    ],
)
def test_bad_fault_settings_name_the_field(faults, named):
    with pytest.raises(ScenarioError, match=named):
        Scenario().replace("faults", **faults)
