"""A validated scenario turned into everything a run needs, once: the reference orbit, the
MPC parameters, the world the plant flies, the agents' and the central node's configs, the
link model and the scheduled events. The in-process run and the swarm both take this bundle;
nothing downstream reads the scenario's fields to derive physics again.

The consumers' settings (agents.plans.PlanSettings, agents.params.CoopSettings) are filled by
name from the scenario's sections (:func:`pick`): a new controller option is a field in the
schema and in the consumer's settings, and nothing here changes.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from ringmpc.agents.api import ControllerSpec
from ringmpc.agents.configs import AgentNodeConfig, CentralNodeConfig, OnBoardForces
from ringmpc.agents.params import CoopSettings, MpcParams, PlanSettings
from ringmpc.agents.registry import controller_spec
from ringmpc.messages.links import LinkFaults, LinkSchedule
from ringmpc.messages.names import Role
from ringmpc.messages.options import pick
from ringmpc.messages.typed import to_jsonable
from ringmpc.orchestrator.scenario.forces import (
    feedforward_forces,
    force_model,
    guidance,
    uses_zonal_chief,
)
from ringmpc.orchestrator.scenario.link_model import link_geometry
from ringmpc.orchestrator.scenario.ring import deorbited_ids, walker
from ringmpc.orchestrator.scenario.scenario import Scenario
from ringmpc.orchestrator.scenario.schema import PlantConfig
from ringmpc.plant.events import Crash, RunEvents
from ringmpc.plant.forces import ForceModel, Spacecraft
from ringmpc.plant.link_geometry import sight_limit_rad
from ringmpc.plant.orbit import ReferenceOrbit
from ringmpc.plant.shell import Shell
from ringmpc.plant.spec import IntegratorSettings, WorldSpec

SPREAD_TAG = 0xD7A6  # the ballistic spread's random stream, apart from the deorbit draw's


@dataclass(frozen=True)
class Built:
    """What a run of ``scenario`` needs, each derived once (:func:`build`): plain fields, so
    a run reads them and never comes back here."""

    scenario: Scenario
    controller: str  # the controller's kind (its name)
    spec: ControllerSpec  # what it is (agents/api.py): central, what it exchanges
    deorbited: tuple[int, ...]
    survivors: tuple[int, ...]
    shell: Shell
    reference: ReferenceOrbit
    forces: ForceModel
    craft: Spacecraft  # the survivors', in plant row order
    params: MpcParams
    links: LinkFaults
    events: RunEvents
    agent: AgentNodeConfig  # what every agent is told (its satellite aside)
    central: CentralNodeConfig  # CentMPC's station
    world: WorldSpec  # the plant's (no observers: the swarm adds its viewer)


def build(scenario: Scenario) -> Built:
    """Everything a run of the (validated) ``scenario`` needs."""
    s, c = scenario, scenario.controller
    spec = controller_spec(c.kind)
    deorbited = tuple(deorbited_ids(s))
    gone = set(deorbited)
    survivors = tuple(i for i in range(s.ring.satellites) if i not in gone)
    shell = walker(s)
    forces = force_model(s.plant)
    reference = reference_orbit(s, forces)
    craft = spacecraft(s.plant, c.mass_kg, s.ring.satellites, s.ring.seed, survivors)
    params = mpc_params(s, reference, forces)
    links, events = link_faults(s), run_events(s)
    onboard = onboard_forces(s)
    planes = () if shell.planes == 1 else tuple(tuple(p) for p in shell.members(survivors))
    agent = AgentNodeConfig(
        kind=c.kind, neighbors=c.neighbors, params=params, exchange=spec.exchange, faults=links,
        plans=pick(PlanSettings, c, s.faults), coop=pick(CoopSettings, c),
        options=to_jsonable(s.section(c.kind)) if spec.options is not None else {},
        onboard=onboard,
    )  # fmt: skip
    one_ring = shell.planes == 1 and shell.phasing == 0
    perturbed = {"model": dataclasses.asdict(forces), "craft": dataclasses.asdict(craft)}
    world = WorldSpec(
        orbit=dataclasses.asdict(reference),
        dt_s=c.dt_s,
        satellites=s.ring.satellites,
        survivors=list(survivors),
        steps=s.run.steps,
        per_side=c.neighbors // 2,
        integrator=dataclasses.asdict(pick(IntegratorSettings, s.plant)),
        controller=Role.CENTRAL if spec.central else Role.AGENT,
        events=to_jsonable(events),
        forces=perturbed if forces.perturbed else {},
        shell={} if one_ring else dataclasses.asdict(shell),
        guidance=guidance(s),
        initial_eci=tle_states(s, survivors),
        links=dataclasses.asdict(geometry) if (geometry := link_geometry(s)) else {},
        link_schedule=to_jsonable(LinkSchedule.of(links)) if links.active else {},
        navigation_fix=bool(onboard.forces),
    )
    return Built(
        scenario=s, controller=c.kind, spec=spec, deorbited=deorbited, survivors=survivors,
        shell=shell, reference=reference, forces=forces, craft=craft, params=params, links=links,
        events=events, agent=agent, central=CentralNodeConfig(params, c.neighbors, planes, onboard),
        world=world,
    )  # fmt: skip


def as_built(scenario: Scenario | Built) -> Built:
    """The bundle of a scenario (built here, once), or the bundle given."""
    return scenario if isinstance(scenario, Built) else build(scenario)


def reference_orbit(s: Scenario, forces: ForceModel) -> ReferenceOrbit:
    o = s.orbit
    ref = ReferenceOrbit(
        altitude_m=o.altitude_m, mu_m3_s2=o.mu_m3_s2, earth_radius_m=o.earth_radius_m,
        inclination_rad=math.radians(o.inclination_deg), raan_rad=math.radians(o.raan_deg),
        chief_period_s=s.conventions.chief_period_s,
    )  # fmt: skip
    if not uses_zonal_chief(s.plant):
        return ref
    from ringmpc.plant.reference import zonal_reference

    return zonal_reference(ref, forces.degree)


def mpc_params(s: Scenario, ref: ReferenceOrbit, forces: ForceModel) -> MpcParams:
    c = s.controller
    # the frame's turn about the orbit normal: the chief's rate in its plane plus the
    # plane's own turn (J2's node drift) projected on the normal
    frame_rate = ref.mean_motion_rad_s + ref.raan_rate_rad_s * math.cos(ref.inclination_rad)
    stiffness = 0.0  # HCW's 3 n^2
    if c.model != "hcw" and forces.degree > 0:
        from ringmpc.plant.reference import schweighart_sedwick_stiffness_s2

        stiffness = schweighart_sedwick_stiffness_s2(ref, forces.degree)
    return MpcParams(
        radius_m=ref.radius_m, mean_motion_rad_s=frame_rate, dt_s=c.dt_s, horizon=c.horizon,
        u_max_m_s2=c.thrust_n / c.mass_kg, alpha_u=c.alpha_u, alpha_theta=c.alpha_theta,
        alpha_rho=c.alpha_rho, alpha_end=c.alpha_end, rho_scale_m=c.rho_scale_m,
        input_weight_scale=input_weight_scale(s),
        input_cost_from_step=s.conventions.input_cost_from_step,
        radial_stiffness_s2=stiffness,
    )  # fmt: skip


def input_weight_scale(s: Scenario) -> float:
    """u_max in the unit alpha_u weighs the input in (conventions.input_weight_unit)."""
    c, unit = s.controller, s.conventions.input_weight_unit
    return {"fraction": 1.0, "m_s2": c.thrust_n / c.mass_kg, "newton": c.thrust_n}[unit]


def link_faults(s: Scenario) -> LinkFaults:
    f = s.faults
    geometry = link_geometry(s)
    return LinkFaults(
        geometric=geometry is not None,
        geometric_delay_max_steps=geometry.max_delay_steps(s.controller.neighbors // 2)
        if geometry is not None else 0,
        geometric_sight_rad=sight_limit_rad(s.orbit.earth_radius_m + s.orbit.altitude_m, geometry)
        if geometry is not None else 0.0,
        seed=f.seed, drop=f.link_drop, delay_steps=f.link_delay_steps,
        cuts=tuple((c[0], c[1], c[2], c[3]) for c in f.link_cuts),  # four each (rules.py)
        partitions=tuple((p[0], p[1], *sorted(p[2:])) for p in f.partitions),
        windows=tuple(drop_window(w) for w in f.drop_windows),
        loss_model=f.link_loss, burst_steps=f.link_burst_steps, burst_loss=f.link_burst_loss,
    )  # fmt: skip


def drop_window(row) -> tuple[float, float, float, float, float]:
    """A faults.drop_windows row as LinkFaults.windows holds it: [first, last, drop] is
    independent drops (burst_steps 0)."""
    first, last, drop, burst_steps, burst_loss = (*row, 0.0, 1.0)[:5]
    return (int(first), int(last), float(drop), float(burst_steps), float(burst_loss))


def run_events(s: Scenario) -> RunEvents:
    """The scheduled agent crashes and mid-run deorbits."""
    f = s.faults
    crashes = tuple(Crash(c[0], c[1], c[2] if len(c) == 3 else None) for c in f.crashes)
    return RunEvents(crashes, tuple((d[0], d[1]) for d in f.deorbits))


def onboard_forces(s: Scenario) -> OnBoardForces:
    """What each satellite models on board (agents/feedforward.py): the plant's atmosphere
    and shadow, the density scaled, its nominal properties (never the seeded spread)."""
    p = s.plant
    return OnBoardForces(
        forces=feedforward_forces(s), density=p.density, exp_density_kg_m3=p.exp_density_kg_m3,
        exp_base_altitude_m=p.exp_base_altitude_m, exp_scale_height_m=p.exp_scale_height_m,
        density_scale=s.controller.feedforward_density_scale, shadow=p.shadow,
        epoch_utc=p.epoch_utc,
        craft=(s.controller.mass_kg, p.drag_area_m2, p.drag_coefficient, p.srp_area_m2,
               p.reflectivity),
        craft_rows=tuple(tuple(float(x) for x in row) for row in p.spacecraft),
    )  # fmt: skip


def spacecraft(plant: PlantConfig, mass_kg: float, satellites: int, seed: int, ids) -> Spacecraft:
    """Each satellite's properties, for the plant rows ``ids``: the common values, the seeded
    spread of the drag area (one draw per satellite of the whole ring, so a satellite's
    value does not depend on who else survives), then the explicit per-satellite rows."""
    import numpy as np

    table = np.tile(
        [mass_kg, plant.drag_area_m2, plant.drag_coefficient, plant.srp_area_m2,
         plant.reflectivity],
        (satellites, 1),
    )  # fmt: skip
    if plant.ballistic_spread > 0.0:
        draw = np.random.default_rng([seed, SPREAD_TAG]).standard_normal(satellites)
        table[:, 1] *= np.maximum(0.1, 1.0 + plant.ballistic_spread * draw)
    for row in plant.spacecraft:
        table[int(row[0]), :] = row[1:]
    rows = table[list(ids)]
    return Spacecraft(*(tuple(float(x) for x in rows[:, j]) for j in range(rows.shape[1])))


def tle_states(s, survivors) -> list:
    """The survivors' ECI states at step 0 from ring.tle_file, as rows; [] without one (the
    plant places them in their slots)."""
    if not s.ring.tle_file:
        return []
    from ringmpc.orchestrator.scenario.tle import tle_start

    states = tle_start(s.ring.tle_file, s.orbit.earth_radius_m).states_eci
    return states[list(survivors)].tolist()
