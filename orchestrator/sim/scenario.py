"""Scenario: frozen configuration loaded from TOML, defaults = the paper's Table 1.

Every field is validated in one place; errors name the field (``controller.neighbors``) and
the allowed values. Unknown or ill-typed fields are errors, never ignored.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import typing
from dataclasses import dataclass, field

import numpy as np

from agents.configs import AgentNodeConfig
from agents.kinds import CONTROLLERS, COOP_EDGES, DMPC_COOP, HOLDER, STALE_PLANS, TREND_STEPS
from agents.params import CoopSettings, MpcParams
from messages.links import LOSS_MODELS, LinkFaults, gilbert_elliott_rates
from orchestrator.sim.forces_config import (
    ForceSettingError,
    force_model,
    spacecraft,
    uses_zonal_chief,
    validate_forces,
)  # fmt: skip
from plant.events import Crash, RunEvents
from plant.forces import (
    ForceModel,
    Spacecraft,
    brahe_constants,
    mean_radial_pull_s2,
    zonal_chief_rates,
)  # fmt: skip
from plant.orbit import MU_EARTH_M3_S2, R_EARTH_M, ReferenceOrbit
from plant.shell import Shell
from plant.spec import IntegratorSettings

INTEGRATORS = ("DOP853", "RK45", "Radau", "LSODA")
MODELS = ("hcw", "schweighart-sedwick")


class ScenarioError(ValueError):
    """A bad scenario value; ``str()`` is the one-line message for the user."""


@dataclass(frozen=True)
class OrbitConfig:
    altitude_m: float = 500e3
    inclination_deg: float = 0.0
    raan_deg: float = 0.0
    mu_m3_s2: float = MU_EARTH_M3_S2
    earth_radius_m: float = R_EARTH_M


@dataclass(frozen=True)
class RingConfig:
    satellites: int = 40
    deorbit: int = 5
    deorbit_ids: list[int] = field(default_factory=list)  # explicit ids override the draw
    seed: int = 0


SHELL_FAILURES = ("shell", "per-plane")


@dataclass(frozen=True)
class ShellConfig:
    """A Walker shell i: T/P/F (plant/shell.py, docs/SCALING.md): ring.satellites = T split
    into ``planes`` = P rings, orbit.inclination_deg = i, ``phasing`` = F. One plane is the
    single ring of the paper."""

    planes: int = 1
    phasing: int = 0  # plane j's satellites start 2 pi F j / T further along
    raan_spread_deg: float = 360.0  # the planes' nodes span this: 360 a delta, 180 a star
    # "shell": ring.deorbit satellites drawn over the whole shell from ring.seed;
    # "per-plane": ring.deorbit drawn in every plane (each from ring.seed and the plane)
    failures: str = "shell"


@dataclass(frozen=True)
class ControllerConfig:
    kind: str = "dmpc-is"
    neighbors: int = 2
    horizon: int = 64
    dt_s: float = 355.0
    thrust_n: float = 0.2
    mass_kg: float = 200.0
    alpha_u: float = 2.5e-3
    alpha_theta: float = 1.0
    alpha_rho: float = 1e-5
    alpha_end: float = 1e5
    # dmpc-coop (agents/cooperative.py): exchanges per step at most, the residual (rad) that
    # ends them early (0: off), the ADMM penalty (0: sqrt(w_theta / gamma)), over-relaxation
    iterations: int = 10
    tolerance: float = 0.0  # 0: always ``iterations`` exchanges
    rho: float = 0.0
    relax: float = 1.8  # 1: plain ADMM
    coop_edges: str = "holder"  # whose edge state counts (agents/kinds.py COOP_EDGES)
    # the warm start's share of each edge's predicted drift (0: off), and that prediction's
    # filter weight (agents/cooperative.py, docs/COOPERATIVE.md)
    coop_drift: float = 0.0
    coop_drift_filter: float = 0.1
    rho_scale_m: float = 1000.0
    # dmpc-is: how a plan that missed a step is used (agents/plans.py, docs/LINKS.md)
    stale_plans: str = "hold"  # the paper's shift and hold; "extrapolate": time-aligned
    extrapolate_steps: int = 0  # "extrapolate": steps past a plan's end moved on (0: no limit)
    trend_steps: int = TREND_STEPS  # "extrapolate": the terminal trend's baseline, steps at least
    # the prediction model: "hcw" (the paper) or "schweighart-sedwick" (HCW's form with J2's
    # mean radial pull, docs/FIDELITY.md); identical to HCW without zonal forces
    model: str = "hcw"


@dataclass(frozen=True)
class RunConfig:
    steps: int = 400


@dataclass(frozen=True)
class PlantConfig:
    method: str = "DOP853"
    rtol: float = 1e-10
    atol: float = 1e-6
    # what acts besides the point mass (plant/forces.py, docs/FIDELITY.md): any of
    # two-body, j2, zonal (J2..J<zonal_degree>), drag, srp, sun, moon
    forces: list[str] = field(default_factory=lambda: ["two-body"])
    zonal_degree: int = 6
    density: str = "harris-priester"  # or "exponential" (the three exp_ fields)
    exp_density_kg_m3: float = 6.967e-13
    exp_base_altitude_m: float = 500e3
    exp_scale_height_m: float = 63.822e3
    shadow: str = "conical"  # or "cylindrical", "off"
    epoch_utc: str = "2024-03-20T12:00:00Z"
    chief: str = "auto"  # the virtual chief: "keplerian", "zonal", or auto (zonal with zonal terms)
    backend: str = "compiled"  # or "brahe": the library per satellite (slow, the reference)
    drag_area_m2: float = 1.0  # every satellite's mass is controller.mass_kg
    drag_coefficient: float = 2.2
    srp_area_m2: float = 1.0
    reflectivity: float = 1.3
    ballistic_spread: float = 0.0  # relative sigma of each drag area, drawn from ring.seed
    # rows [sat, mass_kg, drag_area_m2, drag_coefficient, srp_area_m2, reflectivity]
    spacecraft: list[list[float]] = field(default_factory=list)


@dataclass(frozen=True)
class FaultsConfig:
    """Seeded, reproducible faults on the inter-satellite links (see messages/links.py)."""

    seed: int = 0
    link_drop: float = 0.0  # probability per directed link and message (the mean rate)
    link_loss: str = "independent"  # or "gilbert-elliott": bursts (messages/links.py)
    link_burst_steps: float = 5.0  # gilbert-elliott: mean steps a link stays bad
    link_burst_loss: float = 1.0  # gilbert-elliott: loss probability while bad
    link_delay_steps: int = 0
    link_cuts: list[list[int]] = field(default_factory=list)  # [sender, receiver, first, last]
    partitions: list[list[int]] = field(default_factory=list)  # [first, last, id, id, ...]
    max_plan_age: int = 3  # steps a stale plan is still used (shifted) before the sensed state
    crashes: list[list[int]] = field(default_factory=list)  # [sat, step] or [sat, step, restart]
    deorbits: list[list[int]] = field(default_factory=list)  # [sat, step]: leaves the ring
    router_restarts: list[int] = field(default_factory=list)  # steps (swarm only)


INPUT_WEIGHT_UNITS = ("fraction", "m_s2", "newton")


@dataclass(frozen=True)
class ConventionsConfig:
    """Readings of what the paper leaves open (docs/CALIBRATION.md). The defaults are the
    readings ringmpc always had; each other value is one the paper's text also allows."""

    input_weight_unit: str = "fraction"  # alpha_u weighs u / u_max; or u in m/s^2, or in N
    input_cost_from_step: int = 0  # 0: u(0)..u(Np-1) weighed; 1: eq. 11's sum from k = 1
    chief_period_s: float = 0.0  # 0: the Keplerian period of R; else the chief's period


@dataclass(frozen=True)
class Scenario:
    orbit: OrbitConfig = field(default_factory=OrbitConfig)
    ring: RingConfig = field(default_factory=RingConfig)
    shell: ShellConfig = field(default_factory=ShellConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    run: RunConfig = field(default_factory=RunConfig)
    plant: PlantConfig = field(default_factory=PlantConfig)
    faults: FaultsConfig = field(default_factory=FaultsConfig)
    conventions: ConventionsConfig = field(default_factory=ConventionsConfig)

    # Derived views for the cores -------------------------------------------------------
    def reference_orbit(self) -> ReferenceOrbit:
        o = self.orbit
        ref = ReferenceOrbit(
            altitude_m=o.altitude_m,
            mu_m3_s2=o.mu_m3_s2,
            earth_radius_m=o.earth_radius_m,
            inclination_rad=math.radians(o.inclination_deg),
            raan_rad=math.radians(o.raan_deg),
            chief_period_s=self.conventions.chief_period_s,
        )
        if not uses_zonal_chief(self.plant):
            return ref
        degree = self.force_model().degree
        if ref.inclination_rad == 0.0:  # the equator: the zonal field's exact circular orbit
            rate, raan_rate = zonal_chief_rates(
                ref.radius_m, 0.0, ref.mu_m3_s2, degree, brahe_constants()
            )  # the node means nothing here: the frame turns at the whole rate about the pole
            return dataclasses.replace(ref, zonal_rate_rad_s=rate + raan_rate)
        # scipy's integrator, loaded only for an inclined zonal chief: a scenario is read (by
        # the command line, say) without it (orchestrator/cli/entry.py)
        from plant.chief import zonal_mean_chief

        sma, rate, raan_rate = zonal_mean_chief(
            ref.radius_m, ref.inclination_rad, ref.mu_m3_s2, degree
        )
        return dataclasses.replace(
            ref, zonal_rate_rad_s=rate, raan_rate_rad_s=raan_rate, mean_sma_m=sma
        )

    def force_model(self) -> ForceModel:
        return force_model(self.plant)

    def walker(self) -> Shell:
        """The shell's geometry (one plane: the ring)."""
        w = self.shell
        return Shell(self.ring.satellites, w.planes, w.phasing, math.radians(w.raan_spread_deg))

    def central_planes(self) -> tuple[tuple[int, ...], ...]:
        """What CentMPC's station knows of the shell: its satellites by plane; () for the ring."""
        if self.shell.planes == 1:
            return ()
        return tuple(tuple(p) for p in self.plane_members())

    def plane_members(self, ids=None) -> list[list[int]]:
        """``ids`` (default: the survivors) grouped by plane."""
        return self.walker().members(self.survivor_ids() if ids is None else ids)

    def spacecraft(self) -> Spacecraft:
        """The survivors' properties, in plant row order."""
        r = self.ring
        return spacecraft(
            self.plant, self.controller.mass_kg, r.satellites, r.seed, self.survivor_ids()
        )

    def mpc_params(self) -> MpcParams:
        c, ref = self.controller, self.reference_orbit()
        # the frame's turn about the orbit normal: the chief's rate in its plane plus the
        # plane's own turn (J2's node drift) projected on the normal
        frame_rate = ref.mean_motion_rad_s + ref.raan_rate_rad_s * math.cos(ref.inclination_rad)
        return MpcParams(
            radius_m=ref.radius_m,
            mean_motion_rad_s=frame_rate,
            dt_s=c.dt_s,
            horizon=c.horizon,
            u_max_m_s2=c.thrust_n / c.mass_kg,
            alpha_u=c.alpha_u,
            alpha_theta=c.alpha_theta,
            alpha_rho=c.alpha_rho,
            alpha_end=c.alpha_end,
            rho_scale_m=c.rho_scale_m,
            input_weight_scale=self.input_weight_scale(),
            input_cost_from_step=self.conventions.input_cost_from_step,
            radial_stiffness_s2=self.radial_stiffness_s2(),
        )

    def radial_stiffness_s2(self) -> float:
        """0 (HCW's 3 n^2) or Schweighart and Sedwick's (5 c^2 - 2) n^2, n the Keplerian rate
        of R and (n c)^2 the zonal field's radial pull averaged over the circle, over R."""
        degree = self.force_model().degree
        if self.controller.model == "hcw" or degree == 0:
            return 0.0
        ref = self.reference_orbit()
        pull = mean_radial_pull_s2(
            ref.radius_m, ref.inclination_rad, ref.mu_m3_s2, degree, brahe_constants()
        )
        return 5.0 * pull - 2.0 * ref.keplerian_rate_rad_s**2

    def input_weight_scale(self) -> float:
        """u_max in the unit alpha_u weighs the input in (conventions.input_weight_unit)."""
        c, unit = self.controller, self.conventions.input_weight_unit
        u_max_m_s2 = c.thrust_n / c.mass_kg
        return {"fraction": 1.0, "m_s2": u_max_m_s2, "newton": c.thrust_n}[unit]

    def integrator(self) -> IntegratorSettings:
        return IntegratorSettings(self.plant.method, self.plant.rtol, self.plant.atol)

    def agent_config(self, plan_wait_s: float = 10.0) -> AgentNodeConfig:
        """What every agent of this scenario is told (its satellite aside): the controller,
        never the number of satellites."""
        c = self.controller
        return AgentNodeConfig(
            kind=c.kind, neighbors=c.neighbors, params=self.mpc_params(),
            plan_wait_s=plan_wait_s, faults=self.link_faults(),
            max_plan_age=self.faults.max_plan_age, stale_plans=c.stale_plans,
            extrapolate_steps=c.extrapolate_steps, trend_steps=c.trend_steps,
            coop=CoopSettings(
                c.iterations, c.tolerance, c.rho, c.relax, c.coop_edges, c.coop_drift,
                c.coop_drift_filter,
            ),
        )  # fmt: skip

    def link_faults(self) -> LinkFaults:
        f = self.faults
        return LinkFaults(
            seed=f.seed,
            drop=f.link_drop,
            delay_steps=f.link_delay_steps,
            cuts=tuple(tuple(c) for c in f.link_cuts),
            partitions=tuple((p[0], p[1], frozenset(p[2:])) for p in f.partitions),
            loss_model=f.link_loss,
            burst_steps=f.link_burst_steps,
            burst_loss=f.link_burst_loss,
        )

    def events(self) -> RunEvents:
        """The scheduled agent crashes and mid-run deorbits, checked against the ring."""
        f = self.faults
        crashes = tuple(Crash(c[0], c[1], c[2] if len(c) == 3 else None) for c in f.crashes)
        return RunEvents(crashes, tuple((d[0], d[1]) for d in f.deorbits))

    def deorbited_ids(self) -> list[int]:
        """Explicit ids, or a deterministic draw of ``ring.deorbit`` ids from ``ring.seed``."""
        r = self.ring
        if r.deorbit_ids:
            return sorted(r.deorbit_ids)
        if self.shell.failures == "per-plane":
            per = self.walker().per_plane
            out = []
            for j in range(self.shell.planes):  # each plane its own stream: [seed, plane]
                rng = np.random.default_rng([r.seed, j])
                out += [j * per + int(i) for i in rng.choice(per, size=r.deorbit, replace=False)]
            return sorted(out)
        rng = np.random.default_rng(r.seed)
        return sorted(int(i) for i in rng.choice(r.satellites, size=r.deorbit, replace=False))

    def survivor_ids(self) -> list[int]:
        gone = set(self.deorbited_ids())
        return [i for i in range(self.ring.satellites) if i not in gone]

    def replace(self, section: str, **values) -> Scenario:
        """A copy with some fields of one section changed (then re-validated)."""
        new = dataclasses.replace(
            self, **{section: dataclasses.replace(getattr(self, section), **values)}
        )
        validate(new)
        return new

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


# Loading ------------------------------------------------------------------------------


def _type_name(tp) -> str:
    return getattr(tp, "__name__", str(tp))


def _check_type(where: str, value, tp):
    """Return value converted to tp (int -> float allowed), or raise naming the field."""
    origin = typing.get_origin(tp)
    if origin is list:
        (item,) = typing.get_args(tp)
        if not isinstance(value, list):
            raise ScenarioError(f"{where}: expected a list of {_type_name(item)}, got {value!r}")
        return [_check_type(f"{where}[{k}]", v, item) for k, v in enumerate(value)]
    if tp is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if isinstance(value, bool) or not isinstance(value, tp):
        raise ScenarioError(f"{where}: expected {_type_name(tp)}, got {value!r}")
    if tp is float and not math.isfinite(value):
        raise ScenarioError(f"{where}: expected a finite number, got {value!r}")
    return value


def _section_from(name: str, cls, data) -> object:
    if not isinstance(data, dict):
        raise ScenarioError(f"{name}: expected a table, got {data!r}")
    hints = typing.get_type_hints(cls)
    allowed = {f.name for f in dataclasses.fields(cls)}
    values = {}
    for key, value in data.items():
        if key not in allowed:
            raise ScenarioError(
                f"{name}.{key}: unknown field (allowed: {', '.join(sorted(allowed))})"
            )
        values[key] = _check_type(f"{name}.{key}", value, hints[key])
    return cls(**values)


def scenario_from_dict(data: dict) -> Scenario:
    sections = {f.name: f.type for f in dataclasses.fields(Scenario)}
    hints = typing.get_type_hints(Scenario)
    parts = {}
    for key, value in data.items():
        if key not in sections:
            raise ScenarioError(f"{key}: unknown section (allowed: {', '.join(sorted(sections))})")
        parts[key] = _section_from(key, hints[key], value)
    scenario = Scenario(**parts)
    validate(scenario)
    return scenario


def load_scenario(path) -> Scenario:
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except OSError as exc:
        raise ScenarioError(f"--scenario: cannot read {path}: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"--scenario: {path} is not valid TOML: {exc}") from None
    except UnicodeDecodeError:
        raise ScenarioError(f"--scenario: {path} is not UTF-8 text (a TOML file is)") from None
    return scenario_from_dict(data)


# Validation ---------------------------------------------------------------------------


def _require(ok: bool, message: str) -> None:
    if not ok:
        raise ScenarioError(message)


# The sane range of every number, inclusive; the unit is the field name's. A value outside
# is refused before anything starts (docs/ARCHITECTURE.md, "Input").
LIMITS = {
    "orbit.altitude_m": (100e3, 50e6),  # from low Earth orbit to beyond GEO
    "orbit.inclination_deg": (0.0, 180.0),
    "orbit.raan_deg": (-360.0, 360.0),
    "orbit.mu_m3_s2": (1e5, 1e18),
    "orbit.earth_radius_m": (1e3, 1e9),
    "ring.satellites": (2, 5000),
    "ring.seed": (0, 2**63 - 1),
    "shell.planes": (1, 5000),
    "shell.raan_spread_deg": (1e-6, 360.0),
    "controller.horizon": (1, 1000),
    "controller.dt_s": (1e-3, 86_400.0),
    "controller.thrust_n": (1e-9, 1e4),
    "controller.mass_kg": (1e-3, 1e6),
    "controller.alpha_u": (1e-12, 1e12),
    "controller.alpha_theta": (1e-12, 1e12),
    "controller.alpha_rho": (1e-12, 1e12),
    "controller.alpha_end": (1e-12, 1e12),
    "controller.rho_scale_m": (1e-3, 1e9),
    "controller.iterations": (1, 100_000),
    "controller.tolerance": (0.0, 1.0),
    "controller.rho": (0.0, 1e15),
    "controller.relax": (0.01, 1.99),  # ADMM converges for any value in (0, 2)
    "controller.coop_drift": (0.0, 1.0),
    "controller.coop_drift_filter": (0.01, 1.0),
    "run.steps": (1, 100_000),
    "plant.rtol": (1e-14, 1e-1),
    "plant.atol": (1e-14, 1e3),
    "plant.exp_base_altitude_m": (0.0, 5e6),
    "faults.seed": (0, 2**63 - 1),
    "faults.link_burst_steps": (1.0, 1e6),
    "faults.link_burst_loss": (1e-6, 1.0),
}
MAX_SAT_STEPS = 2_000_000  # ring.satellites x run.steps: the traces stay near 300 MB


def _value(s: Scenario, dotted: str):
    section, name = dotted.split(".")
    return getattr(getattr(s, section), name)


def _in_range(s: Scenario, dotted: str) -> None:
    lo, hi = LIMITS[dotted]
    value = _value(s, dotted)
    ok = math.isfinite(value) and lo <= value <= hi
    span = f"{lo}..{hi}" if isinstance(lo, int) else f"[{lo:g}, {hi:g}]"
    _require(ok, f"{dotted}: must lie in {span}, got {value!r}")


def validate(s: Scenario) -> None:
    """Raise ScenarioError naming the first bad field and what is allowed."""
    r, c = s.ring, s.controller
    for dotted in LIMITS:
        _in_range(s, dotted)
    ids = r.deorbit_ids
    _require(len(set(ids)) == len(ids), f"ring.deorbit_ids: duplicate ids in {ids}")
    bad = [i for i in ids if not 0 <= i < r.satellites]
    _require(not bad, f"ring.deorbit_ids: ids must lie in 0..{r.satellites - 1}, got {bad}")
    _require(0 <= r.deorbit, f"ring.deorbit: must be >= 0, got {r.deorbit}")
    _validate_shell(s)
    per_plane = s.shell.failures == "per-plane" and not ids
    size = s.walker().per_plane if per_plane else r.satellites
    count = len(ids) if ids else r.deorbit
    where = "each plane's" if per_plane else "the"
    _require(
        count <= size - 2,
        f"ring.deorbit: must leave at least 2 of {where} {size} satellites, got {count}",
    )
    _require(
        c.kind in CONTROLLERS,
        f"controller.kind: must be one of {', '.join(CONTROLLERS)}, got {c.kind!r}",
    )
    _require(
        neighbors_ok(c.neighbors),
        f"controller.neighbors: must be a positive even number, got {c.neighbors}",
    )
    smallest = min(len(plane) for plane in s.plane_members())
    in_plane = " of the smallest plane" if s.shell.planes > 1 else ""
    _require(
        c.neighbors < smallest,
        f"controller.neighbors: must be less than the {smallest} surviving satellites"
        f"{in_plane}, got {c.neighbors}",
    )
    _require(
        r.satellites * s.run.steps <= MAX_SAT_STEPS,
        f"run.steps: ring.satellites x run.steps must be <= {MAX_SAT_STEPS:,}, got "
        f"{r.satellites} x {s.run.steps}",
    )
    _require(
        c.model in MODELS,
        f"controller.model: must be one of {', '.join(MODELS)}, got {c.model!r}",
    )
    _require(
        c.coop_edges in COOP_EDGES,
        f"controller.coop_edges: must be one of {', '.join(COOP_EDGES)}, got {c.coop_edges!r}",
    )
    # each end predicts its own replica of an edge, and a step that saturated one end only
    # skips the prediction there: only the holder's edge brings the two back together
    _require(
        c.coop_drift == 0.0 or c.coop_edges == HOLDER,
        f"controller.coop_drift: must be 0 unless controller.coop_edges is {HOLDER!r}, got "
        f"{c.coop_drift!r} with {c.coop_edges!r}",
    )
    _require(
        c.stale_plans in STALE_PLANS,
        f"controller.stale_plans: must be one of {', '.join(STALE_PLANS)}, got {c.stale_plans!r}",
    )
    # the options of "extrapolate": a range each, and their default unless it is chosen
    for name, low, high, default in (
        ("extrapolate_steps", 0, 100_000, 0),
        ("trend_steps", 2, 1000, TREND_STEPS),
    ):
        value = getattr(c, name)
        _require(low <= value <= high, f"controller.{name}: must lie in {low}..{high}, got {value}")
        _require(
            value == default or c.stale_plans == "extrapolate",
            f"controller.{name}: must be {default} unless controller.stale_plans is "
            f"'extrapolate', got {value!r} with {c.stale_plans!r}",
        )
    _validate_faults(s.faults, r.satellites, s.run.steps)
    # a round message late by whole steps would come after its step's exchanges are over
    _require(
        s.faults.link_delay_steps == 0 or c.kind != DMPC_COOP,
        "faults.link_delay_steps: must be 0 for dmpc-coop (its exchanges all happen within "
        f"one step; a message steps late is a lost one: use link_drop), got "
        f"{s.faults.link_delay_steps}",
    )
    _validate_events(s)
    try:
        validate_forces(s.plant, r.satellites)
    except ForceSettingError as exc:
        raise ScenarioError(str(exc)) from None
    _require(
        not uses_zonal_chief(s.plant) or s.conventions.chief_period_s == 0.0,
        "conventions.chief_period_s: must be 0 with the zonal chief (plant.chief), which "
        "sets the chief's rate itself",
    )
    _validate_conventions(s)
    p = s.plant
    _require(
        p.method in INTEGRATORS,
        f"plant.method: must be one of {', '.join(INTEGRATORS)}, got {p.method!r}",
    )


def _validate_shell(s: Scenario) -> None:
    w, total = s.shell, s.ring.satellites
    _require(
        total % w.planes == 0,
        f"shell.planes: must divide ring.satellites ({total}), got {w.planes}",
    )
    _require(
        0 <= w.phasing < w.planes,
        f"shell.phasing: must lie in 0..{w.planes - 1} (shell.planes - 1), got {w.phasing}",
    )
    _require(
        w.failures in SHELL_FAILURES,
        f"shell.failures: must be one of {', '.join(SHELL_FAILURES)}, got {w.failures!r}",
    )
    _require(
        total // w.planes >= 3,
        f"shell.planes: each plane needs at least 3 satellites, got {total} / {w.planes}",
    )


def neighbors_ok(p) -> bool:
    """The one rule for a neighbor count (the scenario's and each of a sweep's)."""
    return isinstance(p, int) and p >= 2 and p % 2 == 0


def link_drop_ok(drop) -> bool:
    """The one rule for a link-drop probability."""
    return isinstance(drop, int | float) and math.isfinite(drop) and 0.0 <= drop <= 1.0


def _validate_faults(f: FaultsConfig, satellites: int, steps: int) -> None:
    drop, delay, age = f.link_drop, f.link_delay_steps, f.max_plan_age
    _require(link_drop_ok(drop), f"faults.link_drop: must lie in [0, 1], got {drop}")
    _require(
        0 <= delay < steps,
        f"faults.link_delay_steps: must lie in 0..{steps - 1} (run.steps - 1), got {delay}",
    )
    _require(0 <= age <= 100_000, f"faults.max_plan_age: must lie in 0..100000, got {age}")
    _require(
        f.link_loss in LOSS_MODELS,
        f"faults.link_loss: must be one of {', '.join(LOSS_MODELS)}, got {f.link_loss!r}",
    )
    if f.link_loss == "gilbert-elliott" and link_drop_ok(drop):
        try:
            gilbert_elliott_rates(drop, f.link_burst_steps, f.link_burst_loss)
        except ValueError as exc:
            raise ScenarioError(f"faults.link_drop: {exc}") from None
    ids = range(satellites)
    for cut in f.link_cuts:
        ok = len(cut) == 4 and cut[0] in ids and cut[1] in ids and cut[0] != cut[1]
        _require(
            ok and 0 <= cut[2] <= cut[3],
            f"faults.link_cuts: each must be [sender, receiver, first, last] with ids in "
            f"0..{satellites - 1} and 0 <= first <= last, got {cut}",
        )
    for part in f.partitions:
        ok = len(part) >= 3 and 0 <= part[0] <= part[1] and all(i in ids for i in part[2:])
        _require(
            ok,
            f"faults.partitions: each must be [first, last, id, ...] with ids in "
            f"0..{satellites - 1}, got {part}",
        )


def _validate_conventions(s: Scenario) -> None:
    v = s.conventions
    _require(
        v.input_weight_unit in INPUT_WEIGHT_UNITS,
        f"conventions.input_weight_unit: must be one of {', '.join(INPUT_WEIGHT_UNITS)}, "
        f"got {v.input_weight_unit!r}",
    )
    _require(
        v.input_cost_from_step in (0, 1),
        f"conventions.input_cost_from_step: must be 0 or 1, got {v.input_cost_from_step!r}",
    )
    o = s.orbit
    kepler = 2.0 * math.pi * math.sqrt((o.earth_radius_m + o.altitude_m) ** 3 / o.mu_m3_s2)
    lo, hi = 0.9 * kepler, 1.1 * kepler
    ok = v.chief_period_s == 0.0 or lo <= v.chief_period_s <= hi
    _require(
        ok and math.isfinite(v.chief_period_s),
        f"conventions.chief_period_s: must be 0 (Keplerian) or within 10 % of the Keplerian "
        f"period, [{lo:.1f}, {hi:.1f}] s, got {v.chief_period_s!r}",
    )


def _validate_events(s: Scenario) -> None:
    f, survivors, steps = s.faults, set(s.survivor_ids()), s.run.steps
    _require(
        not f.crashes or s.controller.kind != "centmpc",
        "faults.crashes: agent crashes need a local controller (fd-mpc, dmpc-is), not centmpc",
    )
    crashed = set()
    for c in f.crashes:
        ok = len(c) in (2, 3) and c[0] in survivors and 0 <= c[1] < steps
        ok = ok and (len(c) == 2 or c[1] < c[2] < steps) and c[0] not in crashed
        crashed.add(c[0] if len(c) else None)
        _require(
            ok,
            f"faults.crashes: each must be [sat, step] or [sat, step, restart_step] with a "
            f"surviving sat, 0 <= step < restart_step < run.steps ({steps}) and one crash per "
            f"sat, got {c}",
        )
    both = crashed & {d[0] for d in f.deorbits if d}
    _require(
        not both,
        f"faults.crashes: a satellite may crash or deorbit, not both: {sorted(both)}",
    )
    gone = set()
    for d in f.deorbits:
        ok = len(d) == 2 and d[0] in survivors and d[0] not in gone and 0 < d[1] < steps
        gone.add(d[0] if d else None)
        _require(
            ok,
            f"faults.deorbits: each must be [sat, step] with a surviving sat (once) and "
            f"0 < step < run.steps ({steps}), got {d}",
        )
    _require(
        len(survivors) - len(gone) >= 2,
        f"faults.deorbits: must leave at least 2 satellites, got {len(gone)} deorbits of "
        f"{len(survivors)} survivors",
    )
    for k in f.router_restarts:
        _require(
            0 < k < steps, f"faults.router_restarts: steps must lie in 1..{steps - 1}, got {k}"
        )
