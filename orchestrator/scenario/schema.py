"""The scenario file's schema: its sections, every field declared once (options.py), defaults
= the paper's Table 1. scenario.py joins them into a Scenario; load.py reads one, checks.py
and rules.py check it, build.py turns it into what a run needs.
"""

from __future__ import annotations

from dataclasses import dataclass

from ringmpc.agents.configs import FEEDFORWARD_FORCES
from ringmpc.agents.kinds import COOP_EDGES, MODELS, STALE_PLANS, TREND_STEPS, Controller
from ringmpc.messages.links import LOSS_MODELS
from ringmpc.messages.node_args import id_list
from ringmpc.messages.options import option
from ringmpc.orchestrator.scenario.flag_types import (
    at_step,
    crash_spec,
    deorbit_spec,
    int_tuple,
    name_list,
    number_tuple,
)
from ringmpc.plant.forces import (
    BACKENDS,
    CHIEFS,
    DENSITY_MODELS,
    FORCES,
    MAX_ZONAL_DEGREE,
    SHADOW_MODELS,
)
from ringmpc.plant.link_geometry import LINK_MODELS, LOSS_FROM_RANGE, RELAYS
from ringmpc.plant.orbit import MU_EARTH_M3_S2, R_EARTH_M
from ringmpc.plant.spec import GUIDANCES, INTEGRATORS

SHELL_FAILURES = ("shell", "per-plane")
GUIDANCE = ("auto", *GUIDANCES)  # controller.guidance
FEEDFORWARD = ("auto", *FEEDFORWARD_FORCES)  # controller.feedforward
INPUT_WEIGHT_UNITS = ("fraction", "m_s2", "newton")
BIG = 1e12  # the sane bound of a weight


@dataclass(frozen=True)
class OrbitConfig:
    """The reference (virtual chief) orbit: circular."""

    altitude_m: float = option(500e3, "altitude of the reference orbit above earth_radius_m",
                               unit="m", low=100e3, high=50e6)  # fmt: skip
    inclination_deg: float = option(0.0, "inclination of the ring's plane", unit="deg",
                                    low=0.0, high=180.0)  # fmt: skip
    raan_deg: float = option(0.0, "right ascension of the ascending node", unit="deg",
                             low=-360.0, high=360.0)  # fmt: skip
    mu_m3_s2: float = option(MU_EARTH_M3_S2, "the central body's gravitational parameter GM",
                             unit="m^3/s^2", low=1e5, high=1e18)  # fmt: skip
    earth_radius_m: float = option(R_EARTH_M, "the central body's equatorial radius", unit="m",
                                   low=1e3, high=1e9)  # fmt: skip


def _deorbit_count_only(count) -> dict:
    return {"deorbit_ids": []}  # --deorbit K: a draw, the explicit ids dropped


def _deorbit_ids_count(ids) -> dict:
    return {"deorbit": len(ids)}


@dataclass(frozen=True)
class RingConfig:
    """The ring: satellite i starts at argument of latitude 2 pi i / satellites."""

    satellites: int = option(40, "satellites in the ring (in a shell: in all its planes)",
                             low=3, high=5000, flag="--sats", metavar="N")  # fmt: skip
    deorbit: int = option(5, "satellites deorbited at the start, drawn from seed", low=0,
                          high=5000, flag="--deorbit", metavar="K", exclusive="deorbit",
                          also_sets=_deorbit_count_only)  # fmt: skip
    deorbit_ids: list[int] = option([], "explicit ids deorbited at the start (overrides the "
                                    "draw)", flag="--deorbit-ids", metavar="I,J,...",
                                    parse=id_list, exclusive="deorbit",
                                    also_sets=_deorbit_ids_count)  # fmt: skip
    seed: int = option(0, "seed of the deorbit draw (and of a shell's ballistic spread)",
                       low=0, high=2**63 - 1, flag="--seed", metavar="S")  # fmt: skip
    tle_file: str = option("", "TLEs or OMMs (.xml, .csv) to start from, one per satellite "
                           "('': the slots); they set satellites, the [orbit] and the epoch "
                           "(orchestrator/scenario/tle.py)", flag="--tle-file",
                           metavar="FILE")  # fmt: skip


@dataclass(frozen=True)
class ShellConfig:
    """A Walker shell i: T/P/F (plant/shell.py, docs/SCALING.md): ring.satellites = T split
    into planes = P rings, orbit.inclination_deg = i, phasing = F. One plane: the paper's ring."""

    planes: int = option(1, "orbital planes; must divide ring.satellites", low=1, high=5000)
    phasing: int = option(0, "Walker F: plane j's satellites start 2 pi F j / T further along; "
                          "below planes", low=0, high=4999)  # fmt: skip
    raan_spread_deg: float = option(360.0, "the planes' nodes span this: 360 a delta, 180 a star",
                                    unit="deg", low=1e-6, high=360.0)  # fmt: skip
    failures: str = option("shell", "how ring.deorbit is drawn: over the whole shell, or that "
                           "many in every plane", choices=SHELL_FAILURES)  # fmt: skip


def _installed_controllers() -> tuple[str, ...]:
    from ringmpc.agents.registry import controllers  # reads the metadata: only when asked

    return tuple(controllers())


@dataclass(frozen=True)
class ControllerConfig:
    """The controller every satellite flies (or CentMPC's station), and its settings."""

    kind: str = option(Controller.DMPC_IS, "the controller: a built-in, or one a plugin "
                       "registers (ringmpc controllers)", choices=tuple(Controller),
                       more_choices=_installed_controllers, flag="--controller")  # fmt: skip
    neighbors: int = option(2, "p: the neighbors each satellite plans against, p / 2 ahead and "
                            "p / 2 behind; below the survivors (of the smallest plane)", low=2,
                            high=4998, rule="even", flag="--neighbors", metavar="P")  # fmt: skip
    horizon: int = option(64, "Np: prediction horizon", unit="steps", low=1, high=1000)
    dt_s: float = option(355.0, "Ts: sampling time", unit="s", low=1e-3, high=86_400.0)
    thrust_n: float = option(0.2, "maximum thrust per axis", unit="N", low=1e-9, high=1e4)
    mass_kg: float = option(200.0, "spacecraft mass", unit="kg", low=1e-3, high=1e6)
    alpha_u: float = option(2.5e-3, "weight of the input, u as a fraction of u_max "
                            "(conventions.input_weight_unit)", low=1e-12, high=BIG)  # fmt: skip
    alpha_theta: float = option(1.0, "weight of the terminal angle error, theta in rad",
                                low=1e-12, high=BIG)  # fmt: skip
    alpha_rho: float = option(1e-5, "weight of the radial error, rho in rho_scale_m",
                              low=1e-12, high=BIG)  # fmt: skip
    alpha_end: float = option(1e5, "weight of the terminal cost", low=1e-12, high=BIG)
    rho_scale_m: float = option(1000.0, "the length unit the weights apply to rho in",
                                unit="m", low=1e-3, high=1e9)  # fmt: skip
    iterations: int = option(10, "rounds controllers (dmpc-coop, a plugin's): neighbor "
                             "exchanges per step at most", low=1,
                             high=100_000, flag="--iterations", metavar="K")  # fmt: skip
    tolerance: float = option(0.0, "dmpc-coop: the residual that ends a step's exchanges "
                              "early (0: off, always iterations exchanges)", unit="rad",
                              low=0.0, high=1.0, flag="--tolerance", metavar="RAD")  # fmt: skip
    min_iterations: int = option(0, "dmpc-coop: exchanges a step makes before the tolerance "
                                 "may end it (the slow modes' lag shows in no residual, "
                                 "docs/COOPERATIVE.md)", low=0, high=100_000,
                                 flag="--min-iterations", metavar="K")  # fmt: skip
    rho: float = option(0.0, "dmpc-coop: the ADMM penalty (0: sqrt(w_theta / gamma))", low=0.0,
                        high=1e15, flag="--coop-rho", metavar="RHO")  # fmt: skip
    relax: float = option(1.8, "dmpc-coop: over-relaxation of the ADMM edge updates (1: plain "
                          "ADMM)", low=0.01, high=1.99, flag="--coop-relax",
                          metavar="A")  # fmt: skip
    coop_edges: str = option(COOP_EDGES[0], "dmpc-coop: an edge's state is its holder's or each "
                             "end's own (agents/kinds.py)", choices=COOP_EDGES,
                             flag="--coop-edges")  # fmt: skip
    coop_drift: float = option(0.0, "dmpc-coop: share of each edge's predicted drift a step "
                               "starts with (0: off; 0.6 pays at p = 2 only, "
                               "docs/COOPERATIVE.md)", low=0.0, high=1.0, flag="--coop-drift",
                               metavar="G")  # fmt: skip
    coop_drift_filter: float = option(0.1, "dmpc-coop: weight of the newest step's change in "
                                      "that prediction", low=0.01, high=1.0,
                                      flag="--coop-drift-filter", metavar="ETA")  # fmt: skip
    stale_plans: str = option(STALE_PLANS[0], "dmpc-is: a late neighbor plan held (the paper) "
                              "or extrapolated in time (docs/LINKS.md)", choices=STALE_PLANS,
                              flag="--stale-plans")  # fmt: skip
    extrapolate_steps: int = option(0, "stale_plans extrapolate: steps past a plan's end moved "
                                    "on at most, then held (0: no limit; 10 under bursty loss)",
                                    unit="steps", low=0, high=100_000,
                                    flag="--extrapolate-steps", metavar="STEPS")  # fmt: skip
    trend_steps: int = option(TREND_STEPS, "stale_plans extrapolate: a neighbor's terminal "
                              "trend is measured over at least this many steps (16 under "
                              "bursty loss)", unit="steps", low=2, high=1000,
                              flag="--trend-steps", metavar="STEPS")  # fmt: skip
    model: str = option(MODELS[0], "the prediction model: HCW (the paper) or Schweighart-"
                        "Sedwick (HCW with J2's mean radial pull, docs/FIDELITY.md)",
                        choices=MODELS)  # fmt: skip
    guidance: str = option(GUIDANCE[0], "what the controllers are told: the osculating states, "
                           "or the J2 mean ones (short-periodic motion removed, "
                           "docs/FIDELITY.md); auto: mean under zonal terms on an inclined "
                           "orbit", choices=GUIDANCE, flag="--guidance")  # fmt: skip
    feedforward: list[str] = option(["auto"], "the forces each satellite models on board and "
                                    "cancels with its thrust: drag, srp; off ([] in a file); "
                                    "auto: those of plant.forces (docs/FIDELITY.md)",
                                    choices=FEEDFORWARD, flag="--feedforward",
                                    metavar="FORCES", parse=name_list)  # fmt: skip
    feedforward_density_scale: float = option(1.0, "the on-board density against the plant's "
                                              "(1: the same model; 0.7: 30 % low)", low=0.0,
                                              high=100.0)  # fmt: skip


@dataclass(frozen=True)
class RunConfig:
    steps: int = option(400, "control steps simulated", unit="steps", low=1, high=100_000,
                        flag="--steps", metavar="STEPS")  # fmt: skip


@dataclass(frozen=True)
class PlantConfig:
    """The plant: its integrator and what acts besides the point mass (docs/FIDELITY.md)."""

    method: str = option("DOP853", "scipy solve_ivp method", choices=INTEGRATORS)
    rtol: float = option(1e-10, "relative tolerance", low=1e-14, high=1e-1)
    atol: float = option(1e-6, "absolute tolerance (m and m/s alike)", low=1e-14, high=1e3)
    forces: list[str] = option(["two-body"], "what acts: two-body, j2, zonal (J2..J<zonal_degree>),"
                               " drag, srp, sun, moon; each once, not j2 and zonal both",
                               choices=FORCES)  # fmt: skip
    zonal_degree: int = option(6, "the highest zonal term of zonal", low=2, high=MAX_ZONAL_DEGREE)
    density: str = option("harris-priester", "the atmosphere of drag (exponential: the exp_ "
                          "fields)", choices=DENSITY_MODELS)  # fmt: skip
    exp_density_kg_m3: float = option(6.967e-13, "exponential: density at exp_base_altitude_m",
                                      unit="kg/m^3", low=1e-30, high=1e3)  # fmt: skip
    exp_base_altitude_m: float = option(500e3, "exponential: base altitude", unit="m", low=0.0,
                                        high=5e6)  # fmt: skip
    exp_scale_height_m: float = option(63.822e3, "exponential: scale height", unit="m",
                                       low=1e-3, high=1e9)  # fmt: skip
    shadow: str = option("conical", "the Earth's shadow of srp", choices=SHADOW_MODELS)
    epoch_utc: str = option("2024-03-20T12:00:00Z", "the epoch of step 0, UTC "
                            "YYYY-MM-DDTHH:MM:SSZ in 1950..2100 (the analytic Sun and Moon)",
                            rule="UTC time")  # fmt: skip
    chief: str = option("auto", "the virtual chief: keplerian, zonal, or auto (zonal with "
                        "zonal terms)", choices=CHIEFS)  # fmt: skip
    backend: str = option("compiled", "the forces compiled, or brahe per satellite (slow, the "
                          "reference)", choices=BACKENDS)  # fmt: skip
    drag_area_m2: float = option(1.0, "every satellite's drag area (mass: controller.mass_kg)",
                                 unit="m^2", low=1e-9, high=1e6)  # fmt: skip
    drag_coefficient: float = option(2.2, "every satellite's drag coefficient", low=1e-9,
                                     high=100.0)  # fmt: skip
    srp_area_m2: float = option(1.0, "every satellite's area facing the Sun", unit="m^2",
                                low=1e-9, high=1e6)  # fmt: skip
    reflectivity: float = option(1.3, "every satellite's reflectivity coefficient", low=1e-9,
                                 high=100.0)  # fmt: skip
    ballistic_spread: float = option(0.0, "relative sigma of each drag area, drawn from "
                                     "ring.seed", low=0.0, high=1.0)  # fmt: skip
    spacecraft: list[list[float]] = option([], "rows [sat, mass_kg, drag_area_m2, "
                                           "drag_coefficient, srp_area_m2, reflectivity] that "
                                           "override the common values", rule="rows")  # fmt: skip


@dataclass(frozen=True)
class FaultsConfig:
    """Seeded, reproducible faults on the inter-satellite links (messages/links.py) and
    scheduled events (plant/events.py)."""

    seed: int = option(0, "seed of the link draws", low=0, high=2**63 - 1)
    link_drop: float = option(0.0, "probability per directed link and message (the mean rate)",
                              low=0.0, high=1.0, flag="--link-drop", metavar="P")  # fmt: skip
    link_loss: str = option(LOSS_MODELS[0], "independent drops or gilbert-elliott bursts",
                            choices=LOSS_MODELS, flag="--link-loss")  # fmt: skip
    link_burst_steps: float = option(5.0, "gilbert-elliott: mean steps a link stays bad",
                                     unit="steps", low=1.0, high=1e6, flag="--link-burst",
                                     metavar="STEPS")  # fmt: skip
    link_burst_loss: float = option(1.0, "gilbert-elliott: loss probability while bad",
                                    low=1e-6, high=1.0)  # fmt: skip
    link_delay_steps: int = option(0, "a plan made at step k is usable from k + 1 + this; "
                                   "below run.steps, 0 for dmpc-coop", unit="steps", low=0,
                                   high=99_999, flag="--link-delay", metavar="STEPS")  # fmt: skip
    link_cuts: list[list[int]] = option([], "[sender, receiver, first, last]: sender -> "
                                        "receiver cut in those steps", rule="rows",
                                        flag="--link-cut", metavar="S,R,FIRST,LAST",
                                        parse=int_tuple("4", "SENDER,RECEIVER,FIRST,LAST"),
                                        repeat=True)  # fmt: skip
    partitions: list[list[int]] = option([], "[first, last, id, ...]: the ids cut off from the "
                                         "rest in those steps", rule="rows", flag="--partition",
                                         metavar="FIRST,LAST,ID,...",
                                         parse=int_tuple("3+", "FIRST,LAST,ID[,ID...]"),
                                         repeat=True)  # fmt: skip
    drop_windows: list[list[float]] = option([], "[first, last, drop] (independent drops) or "
                                             "[first, last, drop, burst_steps, burst_loss] "
                                             "(gilbert-elliott): a drop model of its own in "
                                             "those steps, composed with link_drop's",
                                             rule="rows", flag="--drop-window",
                                             metavar="FIRST,LAST,P[,BURST,LOSS]",
                                             parse=number_tuple((3, 5),
                                                                "FIRST,LAST,P[,BURST,LOSS]"),
                                             repeat=True)  # fmt: skip
    max_plan_age: int = option(3, "steps a late plan is still used (shifted) before the sensed "
                               "state", unit="steps", low=0, high=100_000,
                               flag="--max-plan-age", metavar="STEPS")  # fmt: skip
    crashes: list[list[int]] = option([], "[sat, step] or [sat, step, restart_step]: the agent "
                                      "of sat dies at step (and a new one answers from "
                                      "restart_step)", rule="rows", flag="--crash",
                                      metavar="SAT@STEP[:RESTART]", parse=crash_spec,
                                      repeat=True)  # fmt: skip
    deorbits: list[list[int]] = option([], "[sat, step]: sat leaves the ring at step",
                                       rule="rows", flag="--deorbit-at", metavar="SAT@STEP",
                                       parse=deorbit_spec, repeat=True)  # fmt: skip
    router_restarts: list[int] = option([], "steps at which the router is SIGKILLed and a new "
                                        "one started (swarm only)", unit="steps", low=1,
                                        high=99_999, flag="--router-restart", metavar="STEP",
                                        repeat=True, commands=("swarm",))  # fmt: skip
    # Faults of the network between hosts (--netns-hosts, orchestrator/swarm/netns.py); host 0,
    # the plant's and the orchestrator's, is never cut (the clock would stop with it)
    host_outages: list[list[int]] = option([], "[host, first, last]: the host's interface down "
                                           "in those steps, up again after (--netns-hosts)",
                                           rule="rows", flag="--host-down",
                                           metavar="HOST,FIRST,LAST",
                                           parse=int_tuple("3", "HOST,FIRST,LAST"), repeat=True,
                                           commands=("swarm",))  # fmt: skip
    host_unplugs: list[list[int]] = option([], "[host, step]: the host's link to the bridge "
                                           "removed for good at step (--netns-hosts)",
                                           rule="rows", flag="--host-unplug",
                                           metavar="HOST@STEP", parse=at_step("HOST"),
                                           repeat=True, commands=("swarm",))  # fmt: skip
    host_router_restarts: list[list[int]] = option([], "[host, step]: the host's router "
                                                   "SIGKILLed and a new one started at step "
                                                   "(--netns-hosts)", rule="rows",
                                                   flag="--host-router-restart",
                                                   metavar="HOST@STEP", parse=at_step("HOST"),
                                                   repeat=True, commands=("swarm",))  # fmt: skip
    host_delays: list[list[float]] = option([], "[host, first, last, delay_ms]: tc netem delays "
                                            "the host's interface in those steps "
                                            "(--netns-hosts; refused where netem is missing)",
                                            rule="rows", flag="--host-delay",
                                            metavar="HOST,FIRST,LAST,MS",
                                            parse=number_tuple((4,), "HOST,FIRST,LAST,MS"),
                                            repeat=True, commands=("swarm",))  # fmt: skip


@dataclass(frozen=True)
class LinksConfig:
    """The inter-satellite links' geometry (plant/link_geometry.py, docs/LINKS.md): ideal (the
    paper: any neighbor in reach, no delay), or in sight above a grazing altitude, within a
    range, delayed by the distance; composed with [faults]' drop models."""

    model: str = option(LINK_MODELS[0], "ideal links, or links from geometry", choices=LINK_MODELS,
                        flag="--links")  # fmt: skip
    grazing_altitude_m: float = option(100e3, "geometric: a link's line must pass at least this "
                                       "high (100 km: the Karman line)", unit="m", low=0.0,
                                       high=1e7)  # fmt: skip
    max_range_m: float = option(5000e3, "geometric: the longest link", unit="m", low=1.0,
                                high=1e9, flag="--link-range", metavar="M")  # fmt: skip
    processing_s: float = option(0.01, "geometric: time a hop adds to the light time", unit="s",
                                 low=0.0, high=1e6)  # fmt: skip
    relays: str = option(RELAYS[0], "geometric: a link out of sight relayed through the "
                         "satellites in between in ring order (ring), or not (off)",
                         choices=RELAYS, flag="--relays")  # fmt: skip
    range_loss: str = option(LOSS_FROM_RANGE[0], "geometric: a loss probability from range "
                             "(link-budget: the budget_ fields), composed with faults' drops",
                             choices=LOSS_FROM_RANGE)  # fmt: skip
    budget_tx_power_w: float = option(10.0, "link-budget: transmitted power", unit="W",
                                      low=1e-9, high=1e6)  # fmt: skip
    budget_gain_dbi: float = option(35.0, "link-budget: each end's antenna gain", unit="dBi",
                                    low=-50.0, high=150.0)  # fmt: skip
    budget_frequency_hz: float = option(26e9, "link-budget: carrier frequency", unit="Hz",
                                        low=1e6, high=1e16)  # fmt: skip
    budget_sensitivity_dbw: float = option(-115.0, "link-budget: the received power a message "
                                           "needs", unit="dBW", low=-300.0, high=100.0)  # fmt: skip
    budget_fade_sigma_db: float = option(3.0, "link-budget: sigma of the log-normal fading",
                                         unit="dB", low=1e-3, high=100.0)  # fmt: skip


@dataclass(frozen=True)
class ConventionsConfig:
    """Readings of what the paper leaves open (docs/CALIBRATION.md). The defaults are the
    readings ringmpc always had; each other value is one the paper's text also allows."""

    input_weight_unit: str = option(
        "fraction",
        "the unit alpha_u weighs the input in: a fraction of u_max, m/s^2 or N",
        choices=INPUT_WEIGHT_UNITS,
    )
    input_cost_from_step: int = option(0, "0: u(0)..u(Np-1) weighed; 1: eq. 11's sum from k = 1",
                                       low=0, high=1)  # fmt: skip
    chief_period_s: float = option(0.0, "0: the Keplerian period of R; else the chief's period, "
                                   "within 10 % of it", unit="s", low=0.0, high=1e9)  # fmt: skip


# The sections of a scenario file, in the order the tools list them
SECTIONS = {
    "orbit": OrbitConfig,
    "ring": RingConfig,
    "shell": ShellConfig,
    "controller": ControllerConfig,
    "run": RunConfig,
    "plant": PlantConfig,
    "faults": FaultsConfig,
    "links": LinksConfig,
    "conventions": ConventionsConfig,
}
