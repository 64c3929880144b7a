"""What an agent, or CentMPC's central node, is told: plain data that travels in a node's JSON
config. Free of numerics: the command line writes these before it loads a solver
(orchestrator/cli/entry.py)."""

from __future__ import annotations

from dataclasses import dataclass

from agents.kinds import TREND_STEPS
from agents.params import CoopSettings, MpcParams
from messages.links import NO_FAULTS, LinkFaults


@dataclass(frozen=True)
class AgentConfig:
    sat: int
    kind: str
    neighbors: int
    params: MpcParams
    plan_wait_s: float = 10.0  # how long to wait for a neighbor's plan before doing without
    from_step: int = 0  # the first step this process may be asked about (a restart: later)
    faults: LinkFaults = NO_FAULTS  # seeded link faults, applied to what this agent sends
    max_plan_age: int = 3  # see agents.plans.PlanMemory
    stale_plans: str = "hold"  # how a shifted plan's tail is filled (agents.plans)
    extrapolate_steps: int = 0  # stale_plans "extrapolate": steps moved on at most (0: all)
    trend_steps: int = TREND_STEPS  # stale_plans "extrapolate": the trend's baseline (steps)
    coop: CoopSettings = CoopSettings()  # dmpc-coop's iterations (agents.cooperative)


@dataclass(frozen=True)
class AgentNodeConfig:
    """What an agent process is told, but which satellite it flies (given or claimed):
    nothing here says how many satellites there are."""

    kind: str
    neighbors: int
    params: MpcParams
    plan_wait_s: float = 10.0
    faults: LinkFaults = NO_FAULTS
    max_plan_age: int = 3
    stale_plans: str = "hold"
    extrapolate_steps: int = 0
    trend_steps: int = TREND_STEPS
    coop: CoopSettings = CoopSettings()

    def for_sat(self, sat: int, from_step: int = 0) -> AgentConfig:
        return AgentConfig(
            sat=sat, kind=self.kind, neighbors=self.neighbors, params=self.params,
            plan_wait_s=self.plan_wait_s, from_step=from_step, faults=self.faults,
            max_plan_age=self.max_plan_age, stale_plans=self.stale_plans,
            extrapolate_steps=self.extrapolate_steps, trend_steps=self.trend_steps,
            coop=self.coop,
        )  # fmt: skip


@dataclass(frozen=True)
class CentralNodeConfig:
    params: MpcParams
    neighbors: int
    planes: tuple = ()  # a Walker shell's satellite ids by plane; (): one ring
