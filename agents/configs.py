"""What an agent, or CentMPC's central node, is told: plain data that travels in a node's JSON
config. Free of numerics: the command line writes these before it loads a solver
(orchestrator/cli/entry.py). Built from the scenario once (orchestrator/scenario/build.py)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from ringmpc.agents.params import CoopSettings, MpcParams, PlanSettings
from ringmpc.messages.links import NO_FAULTS, LinkFaults
from ringmpc.messages.names import Exchange


@dataclass(frozen=True)
class AgentNodeConfig:
    """What an agent process is told, but which satellite it flies (given or claimed):
    nothing here says how many satellites there are."""

    kind: str
    neighbors: int
    params: MpcParams
    exchange: str = Exchange.PLANS  # what the controller tells its neighbors (its spec's)
    plan_wait_s: float = 10.0  # how long to wait for a neighbor's plan before doing without
    faults: LinkFaults = NO_FAULTS  # seeded link faults, applied to what this agent sends
    plans: PlanSettings = PlanSettings()  # how late plans are used (agents.plans)
    coop: CoopSettings = CoopSettings()  # dmpc-coop's iterations (agents.cooperative)
    options: dict = field(default_factory=dict)  # a plugin controller's options, as data

    def for_sat(self, sat: int, from_step: int = 0) -> AgentConfig:
        mine = {f.name: getattr(self, f.name) for f in dataclasses.fields(AgentNodeConfig)}
        return AgentConfig(**mine, sat=sat, from_step=from_step)


@dataclass(frozen=True)
class AgentConfig(AgentNodeConfig):
    """One agent's: its node's config and its satellite."""

    sat: int = 0
    from_step: int = 0  # the first step this process may be asked about (a restart: later)


@dataclass(frozen=True)
class CentralNodeConfig:
    params: MpcParams
    neighbors: int
    planes: tuple[tuple[int, ...], ...] = ()  # a Walker shell's ids by plane; (): one ring
