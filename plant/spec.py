"""What a plant is told: its world (orbit, ring, clock, forces) and its node's settings, as
plain data that travels in a node's JSON config. Free of numerics: the command line writes
these before it loads an integrator (orchestrator/cli/entry.py); plant/protocol.py builds the
plant from them."""

from __future__ import annotations

from dataclasses import dataclass, field

INTEGRATORS = ("DOP853", "RK45", "Radau", "LSODA")  # scipy solve_ivp methods the plant takes
GUIDANCES = ("osculating", "mean")  # what the controllers are told (plant/mean_states.py)


@dataclass(frozen=True)
class IntegratorSettings:
    """scipy solve_ivp settings; the defaults keep a one-orbit coast closed to well under 1 m."""

    method: str = "DOP853"
    rtol: float = 1e-10
    atol: float = 1e-6  # m and m/s alike


@dataclass(frozen=True)
class WorldSpec:
    """What the plant needs: the orbit, the ring, the clock."""

    orbit: dict  # ReferenceOrbit fields
    dt_s: float
    satellites: int
    survivors: list[int]
    steps: int
    per_side: int  # satellites sensed on each side
    integrator: dict  # IntegratorSettings fields
    controller: str  # the role that answers: Role.CENTRAL (CentMPC) or Role.AGENT (one each)
    observers: tuple[str, ...] = ()  # roles that should be listening before step 0 ("viewer")
    # once the controllers are ready, how long step 0 waits for the observers: an observer is
    # never the critical path, so one that failed to start cannot hold the run
    observer_grace_s: float = 10.0
    events: dict = field(default_factory=dict)  # plant.events.RunEvents as JSON
    forces: dict = field(default_factory=dict)  # {"model": ForceModel, "craft": Spacecraft}
    shell: dict = field(default_factory=dict)  # plant.shell.Shell fields; {}: one ring
    guidance: str = GUIDANCES[0]  # what the controllers are told: GUIDANCES
    initial_eci: list = field(default_factory=list)  # survivors' (M, 6) states at t = 0, as
    # rows (a start from TLEs); []: each in its slot on the reference orbit
    links: dict = field(default_factory=dict)  # plant.link_geometry.LinkGeometry fields;
    # {}: ideal links (nothing announced)
    # messages.links.LinkSchedule fields: the scenario's cuts, partitions and drop windows,
    # which faults injected live start from (plant/injections.py); {}: no link faults at all
    link_schedule: dict = field(default_factory=dict)
    # each sensing carries the satellite's own ECI state, its navigation fix: its controller
    # models forces on board (agents/feedforward.py)
    navigation_fix: bool = False


@dataclass(frozen=True)
class PlantNodeConfig:
    world: WorldSpec
    traces: str  # where to write the traces (.npz)
    deadline_s: float = 30.0  # wait for a step's commands
    ready_s: float = 120.0  # wait for every controller at the start (and a restarting agent)
    # an agent crashed live is SIGKILLed: only where each agent has a process of its own
    live_crashes: bool = True
    # steps whose network faults the orchestrator carries out (between hosts): the plant
    # waits for it at each (plant/protocol.py PlantProtocol)
    holds: tuple[int, ...] = ()
