"""What an agent, or CentMPC's central node, is told: plain data that travels in a node's JSON
config. Free of numerics: the command line writes these before it loads a solver
(orchestrator/cli/entry.py). Built from the scenario once (orchestrator/scenario/build.py)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from ringmpc.agents.params import CoopSettings, MpcParams, PlanSettings
from ringmpc.messages.links import NO_FAULTS, LinkFaults
from ringmpc.messages.names import Exchange

FEEDFORWARD_FORCES = ("drag", "srp")  # the forces a satellite can model on board


@dataclass(frozen=True)
class OnBoardForces:
    """The non-gravitational forces a satellite models on board and cancels with its thrust
    (agents/feedforward.py): plain data, built from the scenario's plant and controller.

    ``forces``: a subset of FEEDFORWARD_FORCES, () for none. The atmosphere and the Sun are
    the plant's models (``density``, its exponential layer, ``shadow``, ``epoch_utc``), the
    density scaled by ``density_scale`` (1: the plant's own; anything else, a wrong one).
    A satellite's properties are its nominal ones, never the seeded spread the plant flies
    (plant.ballistic_spread): ``craft`` the common [mass_kg, drag_area_m2, Cd, srp_area_m2,
    Cr], ``craft_rows`` the scenario's per-satellite rows [sat, the same five]."""

    forces: tuple[str, ...] = ()
    density: str = "harris-priester"
    exp_density_kg_m3: float = 6.967e-13
    exp_base_altitude_m: float = 500e3
    exp_scale_height_m: float = 63.822e3
    density_scale: float = 1.0
    shadow: str = "conical"
    epoch_utc: str = "2024-03-20T12:00:00Z"
    craft: tuple[float, ...] = (200.0, 1.0, 2.2, 1.0, 1.3)
    craft_rows: tuple[tuple[float, ...], ...] = ()


NO_FORCES = OnBoardForces()  # none modelled: the paper's controllers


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
    onboard: OnBoardForces = NO_FORCES  # the forces it models and cancels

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
    onboard: OnBoardForces = NO_FORCES  # the forces each satellite models and cancels
