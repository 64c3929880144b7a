"""The agent protocol (agents/protocol.py) without any transport: what the swarm's
nondeterminism can do to it (messages in any order, polls before the plans are in) does not
change a single decision, and what it waits for is what the link model and liveness say."""

from __future__ import annotations

import math
import random
from dataclasses import replace

import numpy as np
import pytest

from ringmpc.agents.configs import AgentConfig
from ringmpc.agents.protocol import RESEND_EVERY_S, AgentProtocol, SendCommand
from ringmpc.messages.links import LinkFaults
from ringmpc.messages.schemas import NeighborPlan, Sensing
from ringmpc.orchestrator.scenario import Scenario, build
from ringmpc.orchestrator.sim.runner import make_plant, run_in_process


def scenario(drop: float = 0.0) -> Scenario:
    s = (
        Scenario()
        .replace("ring", satellites=9, deorbit_ids=[2, 6], deorbit=2)
        .replace("controller", kind="dmpc-is", neighbors=2)
        .replace("run", steps=12)
    )
    return s.replace("faults", link_drop=drop) if drop else s


def agents_for(s: Scenario, ids) -> dict[int, AgentProtocol]:
    out = {}
    for sat in ids:
        cfg = replace(build(s).agent, plan_wait_s=5.0).for_sat(sat)
        out[sat] = AgentProtocol(cfg, timer=lambda: 0.0)
    for sat, agent in out.items():
        for peer in out:
            if peer != sat:
                agent.on_peer(peer, appeared=True, alive=True)
    return out


def shuffled_network_run(s: Scenario, seed: int) -> np.ndarray:
    """The run with an adversarial network: sensing and plans delivered in a random order,
    each agent polled at random moments (well inside its plan wait) until it decides."""
    rng = random.Random(seed)
    plant = make_plant(s)
    agents = agents_for(s, plant.ids)
    accel = np.zeros((s.run.steps, len(plant.ids), 3))
    in_flight: list = []  # (recipient, plan) on their way: each copy arrives on its own
    per_side = s.controller.neighbors // 2
    for k in range(s.run.steps):
        cyl = plant.cylindrical()
        col = {sat: c for c, sat in enumerate(plant.ids)}
        events = [("plan", o) for o in in_flight]
        for sat, seen in plant.sensing_from(cyl, per_side).items():
            rows = [col[j] for j in seen]
            sense = Sensing(k, sat, cyl[col[sat]], tuple(seen), cyl[rows].reshape(-1, 6))
            events.append(("sense", sense))
        rng.shuffle(events)
        in_flight, undecided, now = [], set(agents), 0.0
        while events or undecided:
            if events and rng.random() < 0.7:
                tag, item = events.pop()
                if tag == "sense":
                    assert agents[item.sat].on_sense(item, item.sat, now) == []
                else:
                    to, o = item
                    agents[to].on_plan(o.message, o.message.sender)
            else:
                assert events or undecided, "nothing left to deliver"
                sat = rng.choice(sorted(undecided))
                now += 0.001
                assert now < 5.0, "an agent waited for a plan that never comes"
                for o in agents[sat].poll(now):
                    if isinstance(o, SendCommand):
                        accel[k, col[sat]] = o.message.accel_rtn_m_s2
                        undecided.discard(sat)
                    else:
                        in_flight += [(to, o) for to in o.to]
        plant.advance(accel[k])
    return accel


@pytest.mark.parametrize("drop", [0.0, 0.3])
@pytest.mark.parametrize("seed", [0, 1])
def test_any_delivery_order_gives_the_in_process_runs_commands(drop, seed):
    s = scenario(drop)
    expected = run_in_process(s).traces.accel_rtn_m_s2
    got = shuffled_network_run(s, seed)
    np.testing.assert_array_equal(got, expected)


def one_agent(**faults) -> AgentProtocol:
    s = scenario()
    cfg = AgentConfig(
        kind="dmpc-is", neighbors=2, params=build(s).params, plan_wait_s=5.0,
        faults=LinkFaults(**faults), sat=3,
    )  # fmt: skip
    agent = AgentProtocol(cfg, timer=lambda: 0.0)
    for peer in (2, 4):
        agent.on_peer(peer, appeared=True, alive=True)
    return agent


def sense(agent: AgentProtocol, k: int, now: float = 0.0) -> list:
    own = np.zeros(6)
    states = np.zeros((2, 6))
    states[0, 1], states[1, 1] = -0.5, 0.5  # sat 2 behind, sat 4 ahead
    return agent.on_sense(Sensing(k, 3, own, (2, 4), states), 3, now)


def plan_from(agent: AgentProtocol, sender: int, k: int) -> None:
    agent.on_plan(NeighborPlan(k, sender, np.zeros((64, 6))), sender)


def decided(out) -> bool:
    return any(isinstance(o, SendCommand) for o in out)


def test_step_one_waits_for_both_neighbors_plans_until_the_plan_wait():
    agent = one_agent()
    sense(agent, 0)
    assert decided(agent.poll(0.0)), "nothing is due at step 0"
    sense(agent, 1, now=10.0)
    plan_from(agent, 2, 0)
    assert not decided(agent.poll(10.0)) and not decided(agent.poll(14.9))
    assert decided(agent.poll(15.0)) and agent.counts["plan_timeouts"] == 1


def test_a_dead_neighbor_is_not_waited_for():
    agent = one_agent()
    sense(agent, 0)
    agent.poll(0.0)
    sense(agent, 1)
    plan_from(agent, 2, 0)
    agent.on_peer(4, appeared=False, alive=False)
    assert decided(agent.poll(0.0)) and agent.counts["plan_timeouts"] == 0


def test_a_plan_the_link_model_drops_is_not_waited_for():
    agent = one_agent(cuts=((4, 3, 0, 0),))  # 4 -> 3 lost at step 0
    sense(agent, 0)
    agent.poll(0.0)
    sense(agent, 1)
    plan_from(agent, 2, 0)
    assert decided(agent.poll(0.0))


def test_the_plant_asking_again_gets_the_answer_again_at_a_bounded_rate():
    agent = one_agent()
    sense(agent, 0)
    first = agent.poll(0.0)
    again = sense(agent, 0, now=1.0)
    assert [o.message for o in again] == [o.message for o in first]
    assert sense(agent, 0, now=1.0 + RESEND_EVERY_S / 2) == [], "not amplified"
    assert agent.counts["resent"] == 1


def test_the_in_process_run_never_waits():
    out = one_agent()
    sense(out, 0)
    out.poll(0.0)
    sense(out, 1)
    assert decided(out.poll(math.inf)), "plans missing, wait over at once"


def faulty(kind: str) -> Scenario:
    s = scenario().replace("controller", kind=kind)
    if kind == "centmpc":  # no agents to crash
        return s.replace("faults", deorbits=[[7, 6]])
    return s.replace(
        "faults", link_drop=0.2, link_delay_steps=1, crashes=[[4, 3, 5], [8, 9]],
        deorbits=[[7, 6]],
    )  # fmt: skip


@pytest.mark.parametrize("kind", ["dmpc-is", "fd-mpc", "centmpc"])
@pytest.mark.parametrize("seed", [0, 1])
def test_the_simulated_swarm_equals_the_in_process_run(kind, seed):
    """Plant, agents and central node as separate protocols on a network with random
    latencies, liveliness reports and the orchestrator's crash schedule: bit for bit the run."""
    from tests.sim_network import SimulatedSwarm

    s = faulty(kind)
    expected = run_in_process(s).traces
    plant = SimulatedSwarm(s, seed).run()
    assert plant.status == "complete" and plant.missed.sum() == 0
    np.testing.assert_array_equal(plant.traces.accel_rtn_m_s2, expected.accel_rtn_m_s2)
    np.testing.assert_array_equal(plant.traces.eci_m, expected.eci_m)
    np.testing.assert_array_equal(plant.traces.qp_path, expected.qp_path)
    assert plant.rejoined_sats == ([4] if kind != "centmpc" else [])


def misses_after_a_lost_plan(plan_wait_s: float) -> np.ndarray:
    """Satellite 1's plan of step 3 to satellite 3 is lost on the network (no link model
    knows it), the plant's deadline is 0.3 s: per-step deadline misses of the whole ring."""
    from tests.sim_network import SimulatedSwarm

    s = scenario().replace("run", steps=24)
    sim = SimulatedSwarm(s, seed=0, max_latency_s=0.01, deadline_s=0.3, plan_wait_s=plan_wait_s)
    sim.lost = {(1, 3, 3)}
    plant = sim.run()
    return (plant.traces.qp_path == 3).sum(axis=1)  # "missing", per step


def test_a_plan_wait_longer_than_the_deadline_locks_the_ring_in_alternation():
    """The flaw behind the rule: 3 waits past the deadline for the lost plan and skips a
    step, so its neighbors wait for a plan 3 never made, miss, skip, and so on round the
    ring, for good."""
    per_step = misses_after_a_lost_plan(plan_wait_s=10.0)
    assert per_step[:4].sum() == 0 and (per_step[-6:] > 0).all(), per_step


def test_a_plan_wait_within_the_deadline_recovers_from_a_lost_plan():
    per_step = misses_after_a_lost_plan(plan_wait_s=0.15)
    assert per_step.sum() == 0, per_step


def test_a_frozen_agent_costs_only_its_own_step():
    """Agent 3 stopped for 0.35 s at step 4 (the deadline is 0.3 s): one miss, then normal."""
    from tests.sim_network import SimulatedSwarm

    s = scenario().replace("run", steps=24)
    sim = SimulatedSwarm(s, seed=0, max_latency_s=0.01, deadline_s=0.3, plan_wait_s=0.15)
    sim.freeze = (3, 4, 0.35)
    per_step = (sim.run().traces.qp_path == 3).sum(axis=1)
    assert per_step[4] == 1 and per_step.sum() == 1, per_step


def test_a_live_agent_that_answers_nothing_costs_the_deadline_only_until_it_is_quiet():
    """Agent 3 stopped for 20 s at step 4 (deadline 1 s), its token alive all along, as a
    forged one or a node whose receiving thread died: the first QUIET_AFTER_MISSES steps wait
    the deadline, the later ones its QUIET_WAIT_SHARE; once it answers again it is waited for
    in full, and it misses nothing more."""
    from ringmpc.plant.protocol import QUIET_AFTER_MISSES, QUIET_WAIT_SHARE
    from tests.sim_network import SimulatedSwarm

    s = scenario().replace("run", steps=400)
    sim = SimulatedSwarm(s, seed=0, max_latency_s=0.01, deadline_s=1.0, plan_wait_s=0.5)
    sim.freeze = (3, 4, 20.0)
    plant = sim.run()
    missing = plant.traces.qp_path[:, plant.col[3]] == 3
    missed = np.flatnonzero(missing)
    assert missed[0] == 4 and len(missed) == missed[-1] - 3, missed  # one run of misses
    quiet_steps = len(missed) - QUIET_AFTER_MISSES
    # the freeze's 20 s: 10 steps at the deadline, the rest at its share (a tick of the sim)
    assert quiet_steps > (20.0 - QUIET_AFTER_MISSES) / (2 * QUIET_WAIT_SHARE * 1.0), missed
    assert plant.counts["quiet_agents"] == 1 and plant.quiet == set()
    assert missed[-1] < 400 - 50  # it came back, and the run went on without a miss
    others = np.delete(plant.traces.qp_path, plant.col[3], axis=1)
    assert (others[missed[-1] + 5 :] != 3).all()  # its neighbours are whole again too


def test_without_the_quiet_rule_the_same_freeze_costs_the_deadline_every_step(monkeypatch):
    """The rule's other side (the mutation): with quiet never reached, every frozen step
    waits the full deadline, so the same 20 s covers about 20 steps."""
    import ringmpc.plant.protocol as protocol
    from tests.sim_network import SimulatedSwarm

    monkeypatch.setattr(protocol, "QUIET_AFTER_MISSES", 10**9)
    s = scenario().replace("run", steps=60)
    sim = SimulatedSwarm(s, seed=0, max_latency_s=0.01, deadline_s=1.0, plan_wait_s=0.5)
    sim.freeze = (3, 4, 20.0)
    plant = sim.run()
    missed = np.flatnonzero(plant.traces.qp_path[:, plant.col[3]] == 3)
    assert 18 <= len(missed) <= 22 and plant.counts["quiet_agents"] == 0, missed
