"""The in-process run: the swarm's own protocols (plant, agents, central node) over an
in-memory bus, in one process.

The plant protocol owns the clock and the truth; per step its sensing goes to the agents (or
the central node), their plans to each other once every one has decided, their commands back
to the plant, which integrates Ts. Nothing waits: every message that can come has come, so
the deadlines never bite. Scheduled crashes and restarts act as the swarm's processes do: a
crashed agent's liveliness goes down, a restarted one is a fresh protocol whose token is up
before its restart step.
"""

from __future__ import annotations

import math
import time

import numpy as np

from ringmpc.agents.central_protocol import CentralProtocol
from ringmpc.agents.coop_protocol import agent_protocol
from ringmpc.agents.protocol import AgentProtocol, SendCommand, SendPlan
from ringmpc.agents.qp import scaled_model
from ringmpc.messages.blas import one_blas_thread
from ringmpc.messages.links import fault_counters
from ringmpc.messages.names import PATH_CODES, ControlAction, Exchange, PlantPhase, QpPath, Role
from ringmpc.orchestrator.scenario import Built, Scenario, as_built
from ringmpc.orchestrator.sim.output import RunOutput
from ringmpc.plant.protocol import PlantProtocol, Put, PutControl, PutSense, PutTruth, build_plant
from ringmpc.plant.record import Traces
from ringmpc.plant.world import Plant


def make_plant(scenario: Scenario | Built) -> Plant:
    return build_plant(as_built(scenario).world)


def show_step(view, k: int, traces: Traces, decided: dict, plans: dict | None, links=None) -> None:
    """Step k in the viewer, once the plant has recorded it; ``decided``: sat -> anything;
    ``links``: the step's truth's link rows (geometric links)."""
    ring = traces.active[k]
    view.log_truth(k, traces.eci_m[k], traces.cyl[k], ring)
    if links is not None and len(links):
        view.log_links(k, traces.eci_m[k], links)
    view.log_commands(
        k,
        traces.accel_rtn_m_s2[k],
        traces.setpoint[k],
        traces.cyl[k, :, 1],
        traces.step_solve_s[k],
        int(np.sum(traces.qp_path[k] == PATH_CODES[QpPath.FALLBACK])),
        sum(sat not in decided for sat in traces.ring_ids(k)),
        ring,
    )
    if plans is not None:
        view.log_plans(k, plans)


class LocalSwarm:
    """FD-MPC / DMPC-IS: one AgentProtocol per satellite (the swarm's agents run the same
    object), fed in id order. Their plans go through the in-memory bus: delivered once every
    agent has decided, as the swarm's are; the link model inside the protocol drops them.
    Liveliness is in memory too: the plant and the peers hear of crashes and restarts."""

    def __init__(self, run: Built, plant: PlantProtocol):
        self.run, self.plant = run, plant
        self.model = scaled_model(run.params)  # read-only, shared by every agent here
        self.config = run.agent
        self.agents = {i: self._agent(i, 0) for i in plant.ids}
        for sat, agent in self.agents.items():
            plant.on_presence(Role.AGENT, sat, appeared=True, alive=True)
            for peer in self.agents:
                if peer != sat:
                    agent.on_peer(peer, appeared=True, alive=True)
        self.lives = {i: [agent] for i, agent in self.agents.items()}  # every process, by sat
        self.events = {i: {} for i in plant.ids}  # crashes and restarts, per satellite
        self.decided: dict[int, object] = {}  # this step's decisions (for the viewer)

    def _agent(self, sat: int, from_step: int) -> AgentProtocol:
        cfg = self.config.for_sat(sat, from_step)
        plugin = self.run.spec if self.run.spec.make is not None else None
        return agent_protocol(cfg, time.perf_counter, self.model, plugin)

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
        """The agent's process is gone: the plant and the peers see its token vanish."""
        self._count(sat, "crashes")
        self.plant.on_presence(Role.AGENT, sat, appeared=False, alive=False)
        for peer, agent in self.agents.items():
            if peer != sat:
                agent.on_peer(sat, appeared=False, alive=False)

    def restart(self, sat: int, k: int) -> None:
        """A new agent process for step k on: a fresh protocol, an empty plan memory."""
        self._count(sat, "restarts")
        fresh = self.agents[sat] = self._agent(sat, k)
        self.lives[sat].append(fresh)
        self.plant.on_presence(Role.AGENT, sat, appeared=True, alive=True)
        for peer, agent in self.agents.items():
            if peer != sat:
                agent.on_peer(sat, appeared=True, alive=True, answers_from=k)
                fresh.on_peer(peer, appeared=True, alive=True)

    def deliver(self, puts: list[Put]) -> None:
        """The plant's step: a deorbit notice makes the agent leave; sensing to its agent."""
        for put in puts:
            if isinstance(put, PutControl) and put.message.action == ControlAction.DEORBIT:
                for sat in put.message.sats:
                    self.agents.pop(sat, None)
                    for agent in self.agents.values():
                        agent.on_peer(sat, appeared=False, alive=False)
            elif isinstance(put, PutSense) and put.to in self.agents:
                self.agents[put.to].on_sense(put.message, put.to, now_s=0.0)

    def poll(self) -> list:
        """Every agent with a pending step decides; then the plans are delivered. dmpc-coop:
        its rounds go on, each delivered once every agent has published it, until all have
        decided. A pass in which no round goes out does not mean that: an agent whose links
        all drop a round publishes nothing and goes on (with a tolerance, it may be the last
        one still iterating)."""
        commands, self.decided = [], {}
        # every agent begins its step in the first pass and makes one exchange a pass, so K
        # passes decide them all (2 spare); an agent still undecided then stalls the plant
        passes = 2 + self.config.coop.iterations
        for _ in range(passes):
            published = []
            for sat, agent in self.agents.items():
                # in one process every message that can come has come: nothing to wait for
                out = agent.poll(now_s=math.inf)
                sent = [o.message for o in out if isinstance(o, SendCommand)]
                if sent:
                    self.decided[sat] = agent.decision
                commands += sent
                published += [o for o in out if not isinstance(o, SendCommand)]
            for o in published:  # the in-memory bus: one copy per recipient, as the router's
                for to in o.to:
                    if to in self.agents:
                        agent = self.agents[to]
                        deliver = agent.on_plan if isinstance(o, SendPlan) else agent.on_round
                        deliver(o.message, o.message.sender)
            if all(agent.pending is None for agent in self.agents.values()):
                break
        return commands

    def plans(self) -> dict | None:
        if self.config.exchange != Exchange.PLANS:
            return None
        return {sat: d.plan for sat, d in self.decided.items()}


class CentralStation:
    """CentMPC: the swarm's central protocol, fed the plant's truth and sensing."""

    def __init__(self, run: Built, plant: PlantProtocol):
        cfg = run.central
        self.protocol = CentralProtocol(
            cfg.params, cfg.neighbors, time.perf_counter, cfg.planes, cfg.onboard
        )
        plant.on_presence(Role.CENTRAL, 0, appeared=True, alive=True)
        self.decided: dict = {}
        self.counts = None

    def deliver(self, puts: list[Put]) -> None:
        for put in puts:
            if isinstance(put, PutTruth):
                self.protocol.on_truth(put.message)
            elif isinstance(put, PutSense):
                self.protocol.on_sense(put.message, put.to, now_s=0.0)

    def poll(self) -> list:
        commands = [o.message for o in self.protocol.poll()]
        self.decided = {c.sat: c for c in commands}
        return commands

    def plans(self) -> None:
        return None


class LockstepStalled(RuntimeError):
    """The plant did not advance although every command it could get was given."""


def run_in_process(scenario: Scenario | Built, progress=None, view=None, observe=None) -> RunOutput:
    """Run the whole scenario (built once, or its bundle) in this process; ``progress`` is
    called with each finished step.

    ``view`` (an :class:`orchestrator.viewer.ring_view.RingLogger`, optional) is shown every step.
    ``observe(k, traces, decided)`` (benchmarks) sees each step's decisions (sat -> Decision;
    CentMPC: its commands) with the traces, step k's states recorded.
    BLAS runs on one thread meanwhile, as in every node of a swarm (messages/blas.py).
    """
    with one_blas_thread():
        return _run_in_process(as_built(scenario), progress, view, observe)


def _run_in_process(run: Built, progress, view, observe) -> RunOutput:
    t_start = time.perf_counter()
    spec = run.world
    plant = PlantProtocol(spec, deadline_s=math.inf, ready_s=math.inf, timer=time.perf_counter)
    # drawn, if a view is there (geometric links, or link faults)
    plant.links_in_truth = view is not None and (
        plant.geometry is not None or bool(spec.link_schedule)
    )
    local = not run.spec.central  # CentMPC's station has no agents to crash
    brain = LocalSwarm(run, plant) if local else CentralStation(run, plant)
    events = run.events
    puts = plant.poll(0.0)
    while plant.phase != PlantPhase.DONE:
        k = plant.step
        for sat in events.crashes_at(k):  # killed once the step is out, as the swarm does
            brain.crash(sat)
        truth = next((p.message for p in puts if isinstance(p, PutTruth)), None)
        brain.deliver(puts)
        commands = brain.poll()
        for sat in events.restarts_at(k + 1):  # up before the plant waits for it
            brain.restart(sat, k + 1)
        for command in commands:
            plant.on_command(command, command.sat)
        puts = plant.poll(0.0)
        if plant.steps_done != k + 1:
            raise LockstepStalled(f"step {k}: the plant waits for {plant.phase}")
        if view is not None:
            links = None if truth is None else truth.links
            show_step(view, k, plant.traces, brain.decided, brain.plans(), links)
        if observe is not None:
            observe(k, plant.traces, brain.decided)
        if progress is not None:
            progress(k)
    traces = plant.traces
    if view is not None:
        steps = spec.steps
        view.log_truth(steps, traces.eci_m[steps], traces.cyl[steps], traces.active[steps])
    return RunOutput(
        run,
        list(run.deorbited),
        traces,
        time.perf_counter() - t_start,
        plant.plant.rhs_evaluations,
        brain.counts,
    )
