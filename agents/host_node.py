"""Agent host: K spacecraft in one process (``ringmpc swarm --agents-per-process K``).

Each hosted agent is the agent node of one satellite: its own protocol (plan memory, link
faults, counters), its own keys, its own liveliness token and its own message counts. The
process shares what is not an agent's: the event loop, the read-only QP data (one
agents.qp.ScaledModel), the watch on the plant and the peers' tokens, and one Zenoh session
per AGENTS_PER_SESSION agents in the order given (the orchestrator hands a host consecutive
satellites, so mostly neighbors): a message between two agents of one session is delivered
inside the process, not through the router. The results are the one-agent-per-process
swarm's, bit for bit (tests/test_agent_host.py).

The loop decides only for agents that got a message (and, every POLL_S, those still waiting
for plans): with hundreds of agents per process, a step costs each of them one poll, not one
per message the process receives.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import zenoh

from ringmpc.agents.configs import AgentConfig, AgentNodeConfig
from ringmpc.agents.node import AgentNode, claim_satellite, parser
from ringmpc.agents.qp import scaled_model
from ringmpc.messages import keys
from ringmpc.messages.liveness import Presence
from ringmpc.messages.names import Exit, MessageKind, Role
from ringmpc.messages.procfs import process_usage
from ringmpc.messages.run_node import client_bus, node_main
from ringmpc.messages.signals import StopFlag
from ringmpc.messages.transport import (
    POLL_S,
    Bus,
    Lifecycle,
    client_config,
    next_event,
)

SEP = "@"  # a hosted agent's event tags: "<tag>@<sat>"

# Hosted agents share a Zenoh session in groups of this many. Sharing delivers a message
# between agents of one session inside the process (dmpc-coop's step 272 -> 151 ms with 7
# agents a process, docs/COOPERATIVE.md; the 1584-satellite shell's 2.3 -> 1.4 s, groups of
# 1 -> 32, docs/SCALING.md); but a session matches every message against each of its
# subscriptions, so one session for all of 753 agents took 1 s to take in a step's plans.
AGENTS_PER_SESSION = 32


class AgentPort(Bus):
    """One hosted agent's bus: its subscriptions (their events tagged with its satellite,
    into the host's queue), token, publishers and counts, on a session the host gives it and
    closes (shared with the other agents of its group)."""

    def __init__(self, host: Bus, sat: int, session: zenoh.Session):
        super().__init__(session, host.events)
        self.sat = sat

    def subscribe(self, key: str, tag: str) -> None:
        super().subscribe(key, f"{tag}{SEP}{self.sat}")


class AgentHost:
    """The agents of ``configs`` (one per satellite) on ``bus``, until each has left."""

    def __init__(self, bus: Bus, run: str, configs: list[AgentConfig], connect: str):
        self.bus, self.run = bus, run
        model = scaled_model(configs[0].params)  # every agent's is the same (one scenario)
        # the first group on the host's own session, each further group on one opened here
        self.sessions = [
            zenoh.open(client_config(connect))
            for _ in range(AGENTS_PER_SESSION, len(configs), AGENTS_PER_SESSION)
        ]
        groups = [bus.session, *self.sessions]
        self.agents = {}
        for i, c in enumerate(configs):
            port = AgentPort(bus, c.sat, groups[i // AGENTS_PER_SESSION])
            self.agents[c.sat] = AgentNode(port, run, c, model)
        self.size = len(self.agents)
        self.presence = Presence()
        self.life = Lifecycle(bus, run)  # the host's: the plant's token and the run's end
        self.dirty: set[int] = set()  # agents that got a message since their last poll
        self.polled_s = 0.0
        self.controls_seen = False  # a control or the plant's token came since the last look

    def declare(self) -> None:
        self.life.declare()
        self.bus.watch_liveliness(keys.alive_all(self.run, Role.AGENT), "peer")
        for agent in self.agents.values():
            agent.declare_own()

    def handle(self, tag: str, key: str, data) -> None:
        if SEP in tag:
            name, sat = tag.split(SEP)
            agent = self.agents.get(int(sat))
            if agent is not None:
                agent.handle(name, key, data)
                self.dirty.add(agent.cfg.sat)
                if name == MessageKind.SENSE:  # the plant is there (whatever its token says)
                    now = time.monotonic()
                    self.life.heard(now)
                    agent.life.heard(now)
        elif tag == "peer":
            node = self.presence.update(key, data)
            peer, alive = keys.last_int(node), node in self.presence.nodes
            answers_from = keys.token_answers_from(key)
            if peer is not None:  # a token under no satellite id names no peer
                for agent in self.agents.values():
                    agent.protocol.on_peer(peer, bool(data), alive, answers_from)
        elif tag in (MessageKind.CONTROL, Role.PLANT):  # each agent reads the run's controls itself
            self.life.handle(tag, data)
            for agent in self.agents.values():
                agent.life.handle(tag, data)
            self.controls_seen = True

    def decide(self) -> None:
        now = time.monotonic()
        due = self.dirty
        if now - self.polled_s >= POLL_S:  # the waits that may have run out
            due = due | {s for s, a in self.agents.items() if a.protocol.pending is not None}
            self.polled_s = now
        for sat in sorted(due):
            if sat in self.agents:
                self.agents[sat].decide()
        self.dirty = set()
        if self.controls_seen:  # only a control can make an agent leave: look then
            self.controls_seen = False
            for sat in [s for s, a in self.agents.items() if a.life.stopping]:
                self.leave(sat)  # deorbited (or told to stop)

    def leave(self, sat: int, usage: dict | None = None) -> None:
        """The agent reports and goes: its token and keys vanish, the others stay. ``usage``:
        the process's CPU and memory, read once for agents leaving together."""
        agent = self.agents.pop(sat)
        stats = agent.stats(usage)  # the process's CPU and memory, shared with its other agents
        counters = stats.counters | {
            "agents_in_process": self.size,
            "sessions_in_process": 1 + len(self.sessions),
        }
        self.bus.put(
            keys.stats(self.run, Role.AGENT, sat),
            dataclasses.replace(stats, counters=counters),
            once=True,
        )
        agent.bus.close(linger_s=0.0)

    def close(self) -> None:
        """Every agent's entities undeclared (stopped early: some are left), then the
        sessions this host opened; its own is the caller's."""
        for sat in list(self.agents):
            self.agents.pop(sat).bus.close(linger_s=0.0)
        for session in self.sessions:
            session.close()
        self.sessions = []

    def serve(self, stop: StopFlag) -> None:
        while self.agents and not (stop.stopped or self.life.stopping):
            event = next_event(self.bus, POLL_S)
            while event is not None:  # drain before acting
                self.handle(*event)
                event = next_event(self.bus, 0.0)
            self.decide()
            self.life.check(time.monotonic())
        usage = process_usage()
        for sat in list(self.agents):
            self.leave(sat, usage)


def main(argv=None) -> int:
    return node_main(parser(), AgentNodeConfig, start, argv)


def start(config: AgentNodeConfig, args: argparse.Namespace) -> int:
    return run_host(config, args.run, args.connect, args.sats, args.from_step or 0)


def run_host(
    config: AgentNodeConfig, run: str, connect: str, sats=None, from_step: int = 0, count=0
) -> int:
    """The spacecraft ``sats`` in this process until the run ends; ``sats`` None: claim up
    to ``count`` from the plant (as many as it has left)."""
    with client_bus(connect) as (bus, stop):
        if sats is None:
            configs = claim_many(bus, run, config, count, stop)
        else:
            configs = [config.for_sat(sat, from_step) for sat in sats]
        if not configs:
            return Exit.INCOMPLETE
        host = AgentHost(bus, run, configs, connect)
        try:
            host.declare()
            host.serve(stop)
        finally:
            host.close()
    return 0


def claim_many(bus: Bus, run: str, config: AgentNodeConfig, count: int, stop: StopFlag):
    """Up to ``count`` satellites claimed one by one; the first refusal ends the claims (the
    plant has none left), a refusal before any claim is waited out as one agent waits."""
    configs: list[AgentConfig] = []
    while len(configs) < count and not stop.stopped:
        timeout_s = CLAIM_MORE_S if configs else 120.0
        sat, step = claim_satellite(bus, run, stop, timeout_s)
        if sat is None:
            break
        configs.append(config.for_sat(sat, step))
    return configs


CLAIM_MORE_S = 3.0  # after a first claim, how long one more may take before the host starts
