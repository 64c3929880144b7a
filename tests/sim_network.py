"""A simulated swarm for protocol tests: the plant, agent and central protocols as separate
"processes" on a network with random latencies, in simulated time, with no transport.

Every message is delivered after a random latency; every node polls after each delivery and
on a periodic tick; liveliness reports travel like messages; scheduled crashes kill an agent
when the truth of its crash step reaches the orchestrator and start its successor at once, as
the swarm does. What the real swarm adds on top is Zenoh and the operating system.
"""

from __future__ import annotations

import heapq
import itertools
import random
from dataclasses import replace

from ringmpc.agents.central_protocol import CentralProtocol
from ringmpc.agents.kinds import CENTMPC
from ringmpc.agents.protocol import AgentProtocol, SendCommand, SendPlan
from ringmpc.messages import keys
from ringmpc.messages.liveness import Presence
from ringmpc.orchestrator.scenario import Scenario, build
from ringmpc.plant.protocol import PlantProtocol, PutSense, PutTruth

TICK_S = 0.1
PLANT, CENTRAL, ORCHESTRATOR = "plant", "central", "orchestrator"


class SimulatedSwarm:
    def __init__(
        self, scenario: Scenario, seed: int, max_latency_s: float = 0.05,
        deadline_s: float = 30.0, plan_wait_s: float = 10.0,
    ):  # fmt: skip
        self.s, self.rng, self.max_latency_s = scenario, random.Random(seed), max_latency_s
        self.plan_wait_s = plan_wait_s
        self.now = 0.0
        self.queue: list = []
        self.seq = itertools.count()
        self.freeze: tuple[int, int, float] | None = None  # (sat, at its step, for seconds)
        self.lost: set[tuple[int, int, int]] = set()  # plans the network loses unannounced
        self.frozen_until: dict[int, float] = {}
        spec = build(scenario).world
        self.plant = PlantProtocol(spec, deadline_s, ready_s=30.0, timer=lambda: 0.0)
        self.events = build(scenario).events
        self.central = scenario.controller.kind == CENTMPC
        self.nodes: dict = {}  # name -> protocol (agents by satellite id)
        self.presence: dict = {}  # receiver -> Presence (tokens per process, as the adapters)
        self.incarnation: dict[int, str] = {}  # agent -> its live process's token
        if self.central:
            p = scenario.controller
            self.nodes[CENTRAL] = CentralProtocol(build(scenario).params, p.neighbors, lambda: 0)
            self.send(PLANT, ("token", keys.alive("sim", "central", 0) + "/i0", True))
        else:
            for sat in self.plant.ids:
                self.start_agent(sat, 0)
        self.crashed: set[int] = set()

    # The network --------------------------------------------------------------------------
    def send(self, to, item) -> None:
        latency = self.rng.uniform(0.001, self.max_latency_s)
        heapq.heappush(self.queue, (self.now + latency, next(self.seq), to, item))

    def broadcast_token(self, sat: int, up: bool) -> None:
        """A process's own token: another process of the same satellite has another one."""
        token = self.incarnation[sat]
        self.send(PLANT, ("token", token, up))
        for peer in self.nodes:
            if peer != sat:
                self.send(peer, ("token", token, up))

    def token_report(self, receiver, token: str, up: bool) -> tuple[str, int, bool]:
        """(role, node, alive now) after a token report, as an adapter's Presence says."""
        presence = self.presence.setdefault(receiver, Presence())
        node = presence.update(token, up)
        return keys.node_role(node), keys.last_int(node), node in presence.nodes

    def start_agent(self, sat: int, from_step: int) -> None:
        cfg = replace(build(self.s).agent, plan_wait_s=self.plan_wait_s).for_sat(sat, from_step)
        agent = self.nodes[sat] = AgentProtocol(cfg, timer=lambda: 0.0)
        self.presence[sat] = Presence()
        for peer in self.nodes:
            if peer != sat:  # it sees who is up when it starts
                _, node, alive = self.token_report(sat, self.incarnation[peer], True)
                agent.on_peer(node, appeared=True, alive=alive)
        self.incarnation[sat] = keys.alive("sim", "agent", sat) + f"/i{next(self.seq)}"
        self.broadcast_token(sat, True)

    def stop_agent(self, sat: int) -> None:
        self.nodes.pop(sat, None)
        self.broadcast_token(sat, False)

    # Nodes --------------------------------------------------------------------------------
    def plant_puts(self, puts) -> None:
        for put in puts:
            if isinstance(put, PutTruth):
                self.send(ORCHESTRATOR, ("truth", put.message))
                if self.central:
                    self.send(CENTRAL, ("truth", put.message))
            elif isinstance(put, PutSense):
                self.send(CENTRAL if self.central else put.to, ("sense", put.message))
            else:
                for name in list(self.nodes):
                    self.send(name, ("control", put.message))

    def node_outputs(self, sender, out) -> None:
        for o in out:
            if isinstance(o, SendCommand):
                self.send(PLANT, ("cmd", o.message))
                continue
            tag = "plan" if isinstance(o, SendPlan) else "round"
            for to in o.to:  # one publication, a copy per recipient (the router's job)
                if (sender, to, o.message.step) not in self.lost:  # lost: no link model knows
                    self.send(to, (tag, o.message))

    def frozen(self, to, item) -> bool:
        """A process stopped (SIGSTOP, a long pause): what reaches it waits until it thaws."""
        if self.freeze is not None and to == self.freeze[0] and item[0] == "sense":
            sat, step, for_s = self.freeze
            if item[1].step == step and to not in self.frozen_until:
                self.frozen_until[to] = self.now + for_s
        if self.now < self.frozen_until.get(to, -1.0):
            heapq.heappush(self.queue, (self.frozen_until[to], next(self.seq), to, item))
            return True
        return False

    def deliver(self, to, item) -> None:
        if self.frozen(to, item):
            return
        tag = item[0]
        if to == PLANT:
            if tag == "token":
                role, node, alive = self.token_report(PLANT, item[1], item[2])
                self.plant.on_presence(role, node, appeared=item[2], alive=alive)
            else:
                self.plant.on_command(item[1], item[1].sat)
            self.plant_puts(self.plant.poll(self.now))
        elif to == ORCHESTRATOR:
            self.orchestrate(item[1].step)
        elif to in self.nodes:
            node = self.nodes[to]
            if tag == "control":
                if to in item[1].sats:  # deorbited: the agent leaves
                    self.stop_agent(to)
                return
            if tag == "token":
                _, peer, alive = self.token_report(to, item[1], item[2])
                node.on_peer(peer, appeared=item[2], alive=alive)
            elif tag == "truth":
                node.on_truth(item[1])
            elif tag == "sense":
                self.node_outputs(to, node.on_sense(item[1], item[1].sat, self.now))
            elif tag == "plan":
                node.on_plan(item[1], item[1].sender)
            self.node_outputs(to, node.poll() if self.central else node.poll(self.now))

    def orchestrate(self, step: int) -> None:
        """The orchestrator's fault schedule, on seeing the truth of ``step``."""
        for sat in self.events.crashes_at(step):
            if sat not in self.crashed:
                self.crashed.add(sat)
                self.stop_agent(sat)
                crash = self.events.crash_of(sat)
                if crash.restart is not None:
                    self.start_agent(sat, crash.restart)

    def run(self, max_sim_s: float = 36_000.0):
        self.plant_puts(self.plant.poll(self.now))
        next_tick = TICK_S
        while self.plant.phase != "done":
            if self.queue and self.queue[0][0] <= next_tick:
                self.now, _, to, item = heapq.heappop(self.queue)
                self.deliver(to, item)
            else:  # nothing before the tick: everyone polls (waits can time out)
                self.now, next_tick = next_tick, next_tick + TICK_S
                self.plant_puts(self.plant.poll(self.now))
                for name, node in list(self.nodes.items()):
                    if self.now < self.frozen_until.get(name, -1.0):
                        continue
                    self.node_outputs(name, node.poll() if self.central else node.poll(self.now))
            assert self.now < max_sim_s, f"stalled in {self.plant.phase} at {self.plant.step}"
        return self.plant
