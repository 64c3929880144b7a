"""The in-process lockstep runner: the same control law and plant as the swarm, in one process.

Per step k: the plant's truth gives each satellite its own state and the states of the
satellites it senses; each controller decides from those and (DMPC-IS) the plans addressed
to it at k-1; the plant integrates Ts with the commands.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from agents.central import CentralController
from agents.controllers import CENTMPC, DMPC_IS, Decision
from agents.protocol import AgentConfig, AgentProtocol
from agents.qp import ScaledModel
from messages.links import fault_counters
from messages.schemas import Sensing
from orchestrator.scenario import Scenario
from plant.record import PATH_CODES, Traces
from plant.world import Plant, ring_plant

PATH_NAMES = {code: name for name, code in PATH_CODES.items()}


def make_plant(scenario: Scenario) -> Plant:
    return ring_plant(
        scenario.reference_orbit(),
        scenario.controller.dt_s,
        scenario.ring.satellites,
        scenario.survivor_ids(),
        scenario.integrator(),
    )


def record_decisions(traces: Traces, k: int, decisions: dict[int, Decision], solve_s: dict):
    """The step's commands; a satellite without a decision keeps zero thrust, path "missing"."""
    for col, sat in enumerate(traces.ids):
        d = decisions.get(sat)
        if d is not None:
            traces.record_command(
                k, col, d.accel_m_s2, d.setpoint_theta_rad, solve_s[sat], d.qp.path,
                d.plans_missing,
            )  # fmt: skip


def show_step(view, k: int, traces: Traces, decisions: dict[int, Decision], plans: bool) -> None:
    ring = traces.active[k]
    view.log_truth(k, traces.eci[k], traces.cyl[k], ring)
    paths = [PATH_NAMES[int(code)] for code in traces.qp_path[k]]
    view.log_commands(
        k,
        traces.accel[k],
        traces.setpoint[k],
        traces.cyl[k, :, 1],
        traces.step_solve_s[k],
        paths,
        sum(sat not in decisions for sat in traces.ring_ids(k)),
        ring,
    )
    if plans:
        view.log_plans(k, {sat: d.plan for sat, d in decisions.items()})


class LocalSwarm:
    """FD-MPC / DMPC-IS: one AgentProtocol per satellite (the swarm's agents run the same
    object), fed in id order. Their plans go through an in-memory bus: delivered once every
    agent has decided, as the swarm's are; the link model inside the protocol drops them."""

    def __init__(self, scenario: Scenario, ids):
        self.params = scenario.mpc_params()
        self.model = ScaledModel(self.params)  # read-only, shared by every agent here
        self.scenario = scenario
        self.agents = {i: self._agent(i, 0) for i in ids}
        for sat, agent in self.agents.items():
            for peer in self.agents:
                if peer != sat:
                    agent.on_peer(peer, appeared=True, alive=True)
        self.lives = {i: [agent] for i, agent in self.agents.items()}  # every process, by sat
        self.events = {i: {} for i in ids}  # crashes and restarts, per satellite

    def _agent(self, sat: int, from_step: int) -> AgentProtocol:
        c = self.scenario.controller
        cfg = AgentConfig(
            sat=sat,
            kind=c.kind,
            neighbors=c.neighbors,
            params=self.params,
            from_step=from_step,
            faults=self.scenario.link_faults(),
            max_plan_age=self.scenario.faults.max_plan_age,
        )
        return AgentProtocol(cfg, time.perf_counter, self.model)

    @property
    def counts(self) -> dict[int, dict]:
        """Per-satellite fault counters, summed over the agent's lives, and its events."""
        out = {}
        for sat, lives in self.lives.items():
            row = fault_counters()
            for agent in lives:
                for name in row:
                    row[name] += agent.faults[name]
            out[sat] = row | self.events[sat]
        return out

    def _count(self, sat: int, event: str) -> None:
        self.events[sat][event] = self.events[sat].get(event, 0) + 1

    def crash(self, sat: int) -> None:
        """The agent's process is gone: its peers see its token vanish."""
        self._count(sat, "crashes")
        for peer, agent in self.agents.items():
            if peer != sat:
                agent.on_peer(sat, appeared=False, alive=False)

    def restart(self, sat: int, k: int) -> None:
        """A new agent process from step k: a fresh protocol with an empty plan memory."""
        self._count(sat, "restarts")
        fresh = self.agents[sat] = self._agent(sat, k)
        self.lives[sat].append(fresh)
        for peer, agent in self.agents.items():
            if peer != sat:
                agent.on_peer(sat, appeared=True, alive=True)
                fresh.on_peer(peer, appeared=True, alive=True)

    def leave(self, sat: int) -> None:
        """A deorbited satellite's agent is gone for good."""
        self.agents.pop(sat, None)
        for agent in self.agents.values():
            agent.on_peer(sat, appeared=False, alive=False)

    def decide(self, k: int, own: dict, sensed: dict) -> tuple[dict, dict, float]:
        """Decisions of the satellites in ``own`` (the ones whose agent answers at k)."""
        decisions, times, plans = {}, {}, []
        for sat in own:
            agent = self.agents[sat]
            seen = sensed[sat]
            states = np.array([seen[j] for j in seen]).reshape(-1, 6)
            agent.on_sense(Sensing(k, sat, own[sat], tuple(seen), states), sat, now_s=0.0)
            # in one process every plan that can come has come: no reason to wait
            out = agent.poll(now_s=math.inf)
            command = next(o.message for o in out if o.kind == "cmd")
            decisions[sat], times[sat] = agent.decision, command.solve_s
            plans += [o for o in out if o.kind == "plan"]
        for o in plans:  # the in-memory bus
            if o.to in self.agents:
                self.agents[o.to].on_plan(o.message, o.message.sender)
        return decisions, times, sum(times.values())


class CentralStation:
    """CentMPC: one joint solve from every state."""

    def __init__(self, scenario: Scenario, ids):
        self.controller = CentralController(scenario.mpc_params(), scenario.controller.neighbors)
        self.ids = list(ids)

    def decide(self, _k: int, own: dict, sensed: dict) -> tuple[dict, dict, float]:
        t0 = time.perf_counter()
        decisions = self.controller.decide_all(own)
        elapsed = time.perf_counter() - t0
        return decisions, {sat: elapsed for sat in self.ids}, elapsed


def apply_events(events, k: int, plant: Plant, brain) -> None:
    """Step k's deorbits, crashes and restarts (plant.events); CentMPC has no agents."""
    local = isinstance(brain, LocalSwarm)
    for sat in events.deorbits_at(k):
        plant.deorbit(sat)
        if local:
            brain.leave(sat)
    for sat in events.crashes_at(k):
        brain.crash(sat)
    for sat in events.restarts_at(k):
        brain.restart(sat, k)


@dataclass
class RunOutput:
    scenario: Scenario
    deorbited: list[int]
    traces: Traces
    wall_time_s: float
    rhs_evaluations: int
    faults: dict | None = None  # per satellite fault counters (see messages.links)
    run_faults: dict | None = None  # run-wide ones (the swarm: router restarts, re-asks)


def run_in_process(
    scenario: Scenario, progress=None, keep_plans: bool = False, view=None
) -> RunOutput:
    """Run the whole scenario in this process; ``progress`` is called with each finished step.

    ``view`` (an :class:`orchestrator.ring_view.RingLogger`, optional) is shown every step.
    """
    t_start = time.perf_counter()
    plant = make_plant(scenario)
    ids = plant.ids
    steps = scenario.run.steps
    per_side = scenario.controller.neighbors // 2
    brain = (
        CentralStation(scenario, ids)
        if scenario.controller.kind == CENTMPC
        else LocalSwarm(scenario, ids)
    )
    traces = Traces(ids, steps)
    events = scenario.events()
    for k in range(steps):
        apply_events(events, k, plant, brain)
        cyl = plant.cylindrical()
        traces.record_truth(k, cyl, plant.state_eci, plant.active)
        row = {sat: cyl[col] for col, sat in enumerate(ids) if plant.active[col]}
        sensed = {
            sat: {j: row[j] for j in seen}
            for sat, seen in plant.sensing_from(cyl, per_side).items()
        }
        answering = {sat: x for sat, x in row.items() if events.controlled(sat, k)}
        decisions, times, step_time = brain.decide(k, answering, sensed)
        record_decisions(traces, k, decisions, times)
        traces.step_solve_s[k] = step_time
        if keep_plans:
            traces.plans.append({sat: d.plan for sat, d in decisions.items()})
        if view is not None:
            show_step(view, k, traces, decisions, scenario.controller.kind == DMPC_IS)
        plant.advance(traces.accel[k])
        if progress is not None:
            progress(k)
    traces.record_truth(steps, plant.cylindrical(), plant.state_eci, plant.active)
    if view is not None:
        view.log_truth(steps, traces.eci[steps], traces.cyl[steps], traces.active[steps])
    return RunOutput(
        scenario,
        scenario.deorbited_ids(),
        traces,
        time.perf_counter() - t_start,
        plant.rhs_evaluations,
        getattr(brain, "counts", None),
    )
