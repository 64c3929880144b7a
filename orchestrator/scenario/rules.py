"""The scenario's rules across fields, each stated once. A field's own range and allowed
values are the schema's (load.check_field); what is here needs two fields or more."""

from __future__ import annotations

import math
from datetime import datetime

from ringmpc.agents.kinds import HOLDER, TREND_STEPS
from ringmpc.agents.registry import controller_spec
from ringmpc.messages.links import gilbert_elliott_rates
from ringmpc.messages.names import Exchange
from ringmpc.orchestrator.scenario.errors import ScenarioError
from ringmpc.orchestrator.scenario.forces import mean_guidance_possible, uses_zonal_chief
from ringmpc.orchestrator.scenario.link_model import link_geometry
from ringmpc.orchestrator.scenario.ring import plane_members, survivor_ids, walker

MAX_SAT_STEPS = 2_000_000  # ring.satellites x run.steps: the traces stay near 300 MB
EPOCH_FORMATS = ("%Y-%m-%dT%H:%M:%SZ", "%Y-%m-%dT%H:%M:%S.%fZ")
CRAFT_FIELDS = ("mass_kg", "drag_area_m2", "drag_coefficient", "srp_area_m2", "reflectivity")
# the options that mean something only with stale_plans = "extrapolate"
EXTRAPOLATE_ONLY = {"extrapolate_steps": 0, "trend_steps": TREND_STEPS}


# The rules below, as docs/SCENARIO.md states them (reference.py): said where they are coded
RULES = f"""- `ring.deorbit` (or the count of `ring.deorbit_ids`) leaves at least 2 satellites (with
  `shell.failures = "per-plane"`: of each plane); `ring.deorbit_ids` are distinct ids of the ring.
- `shell.planes` divides `ring.satellites`, each plane has at least 3; `shell.phasing` is below
  `shell.planes`.
- `controller.neighbors` is even and below the survivors (of the smallest plane).
- `ring.satellites` x `run.steps` is at most {MAX_SAT_STEPS:,}.
- `controller.coop_drift` is 0 unless `controller.coop_edges` is `holder`.
- `controller.min_iterations` is at most `controller.iterations`, and 0 unless
  `controller.tolerance` is set.
- `controller.extrapolate_steps` and `controller.trend_steps` keep their defaults unless
  `controller.stale_plans` is `extrapolate`.
- `faults.link_delay_steps` is below `run.steps`, and 0 for `dmpc-coop`.
- `faults.link_loss = "gilbert-elliott"`: `faults.link_drop` is reachable with the burst
  length and loss (at most `link_burst_loss * L / (L + 1)`, L = `link_burst_steps`).
- `faults.drop_windows` rows are `[first, last, drop]` or `[first, last, drop, burst_steps,
  burst_loss]` with whole steps, a drop in 0..1 and (bursts) a reachable mean, as above.
- `faults.link_cuts`, `faults.partitions`, `faults.crashes` and `faults.deorbits` name
  survivors (crashes and deorbits: once each, not both) and steps of the run; a cut's ends and
  one of a partition's ids are still in the ring at its first step; crashes need a local
  controller (not `centmpc`); the deorbits leave 2 satellites.
- `plant.forces`: at least one, each once, not `j2` and `zonal` both; `plant.spacecraft` rows
  name satellites of the ring with positive values.
- `conventions.chief_period_s` is 0 with the zonal chief (`plant.chief`), else 0 or within
  10 % of the Keplerian period.
- `[links]` (`model = "geometric"`): `links.grazing_altitude_m` is below `orbit.altitude_m`
  (else no link is ever in sight); for a rounds controller (`dmpc-coop`) a path at
  `links.max_range_m` (relayed: over p / 2 hops) takes less than `controller.dt_s` (its
  exchanges all happen within one step); the `link-budget` fields count only with
  `links.range_loss = "link-budget"`.
- `controller.feedforward` is `["auto"]` or forces of `plant.forces` among `drag` and `srp`
  (a satellite models only what acts on it).
- `controller.guidance = "mean"` needs zonal terms in `plant.forces` (`j2` or `zonal`), the
  zonal chief and an inclined orbit (`orbit.inclination_deg` strictly between 0 and 180).
"""


def _require(ok: bool, message: str) -> None:
    if not ok:
        raise ScenarioError(message)


def neighbors_ok(p) -> bool:
    """The one rule for a neighbor count (the scenario's and each of a sweep's)."""
    return isinstance(p, int) and p >= 2 and p % 2 == 0


def link_drop_ok(drop) -> bool:
    """The one rule for a link-drop probability."""
    return isinstance(drop, int | float) and math.isfinite(drop) and 0.0 <= drop <= 1.0


def check_rules(s) -> None:
    """Raise ScenarioError naming the first field whose rule fails."""
    _check_ring(s)
    _check_controller(s)
    _check_faults(s)
    _check_events(s)
    _check_plant(s)
    _check_conventions(s)
    _check_guidance(s)
    _check_feedforward(s)
    _check_links(s)


def _check_ring(s) -> None:
    r, w = s.ring, s.shell
    ids = r.deorbit_ids
    _require(len(set(ids)) == len(ids), f"ring.deorbit_ids: duplicate ids in {ids}")
    bad = [i for i in ids if not 0 <= i < r.satellites]
    _require(not bad, f"ring.deorbit_ids: ids must lie in 0..{r.satellites - 1}, got {bad}")
    _require(
        r.satellites % w.planes == 0,
        f"shell.planes: must divide ring.satellites ({r.satellites}), got {w.planes}",
    )
    _require(
        w.phasing < w.planes,
        f"shell.phasing: must lie in 0..{w.planes - 1} (shell.planes - 1), got {w.phasing}",
    )
    _require(
        r.satellites // w.planes >= 3,
        f"shell.planes: each plane needs at least 3 satellites, got {r.satellites} / {w.planes}",
    )
    per_plane = w.failures == "per-plane" and not ids
    size = walker(s).per_plane if per_plane else r.satellites
    count = len(ids) if ids else r.deorbit
    where = "each plane's" if per_plane else "the"
    _require(
        count <= size - 2,
        f"ring.deorbit: must leave at least 2 of {where} {size} satellites, got {count}",
    )
    _require(
        r.satellites * s.run.steps <= MAX_SAT_STEPS,
        f"run.steps: ring.satellites x run.steps must be <= {MAX_SAT_STEPS:,}, got "
        f"{r.satellites} x {s.run.steps}",
    )


def _check_controller(s) -> None:
    c = s.controller
    _require(
        neighbors_ok(c.neighbors),
        f"controller.neighbors: must be a positive even number, got {c.neighbors}",
    )
    smallest = min(len(plane) for plane in plane_members(s))
    in_plane = " of the smallest plane" if s.shell.planes > 1 else ""
    _require(
        c.neighbors < smallest,
        f"controller.neighbors: must be less than the {smallest} surviving satellites"
        f"{in_plane}, got {c.neighbors}",
    )
    # each end predicts its own replica of an edge, and a step that saturated one end only
    # skips the prediction there: only the holder's edge brings the two back together
    _require(
        c.coop_drift == 0.0 or c.coop_edges == HOLDER,
        f"controller.coop_drift: must be 0 unless controller.coop_edges is {HOLDER!r}, got "
        f"{c.coop_drift!r} with {c.coop_edges!r}",
    )
    _require(
        c.min_iterations <= c.iterations,
        f"controller.min_iterations: must be at most controller.iterations ({c.iterations}), "
        f"got {c.min_iterations}",
    )
    _require(
        c.min_iterations == 0 or c.tolerance > 0.0,
        f"controller.min_iterations: must be 0 unless controller.tolerance is set, got "
        f"{c.min_iterations}",
    )
    for name, default in EXTRAPOLATE_ONLY.items():
        value = getattr(c, name)
        _require(
            value == default or c.stale_plans == "extrapolate",
            f"controller.{name}: must be {default} unless controller.stale_plans is "
            f"'extrapolate', got {value!r} with {c.stale_plans!r}",
        )


def _check_links(s) -> None:
    g = s.links
    if g.model == "ideal":
        return
    _require(
        g.grazing_altitude_m < s.orbit.altitude_m,
        f"links.grazing_altitude_m: must be below orbit.altitude_m ({s.orbit.altitude_m:g} m: "
        f"no link could be in sight), got {g.grazing_altitude_m:g}",
    )
    geometry = link_geometry(s)
    assert geometry is not None  # the model is geometric
    late = geometry.max_delay_steps(s.controller.neighbors // 2)
    _require(
        late == 0 or controller_spec(s.controller.kind).exchange != Exchange.ROUNDS,
        f"links.processing_s: a path may take {late} step(s) and {s.controller.kind}'s exchanges "
        f"all happen within one step: must keep max_range_m / c + processing_s (per hop) below "
        f"controller.dt_s, got {g.processing_s:g}",
    )
    if g.range_loss != "link-budget":
        from ringmpc.orchestrator.scenario.schema import LinksConfig

        changed = [n for n in LinksConfig.__dataclass_fields__ if n.startswith("budget_")
                   and getattr(g, n) != getattr(LinksConfig(), n)]  # fmt: skip
        _require(
            not changed,
            f"links.{changed[0] if changed else ''}: counts only with links.range_loss = "
            f'"link-budget", got range_loss = "{g.range_loss}"',
        )


def _check_faults(s) -> None:
    f, satellites, steps = s.faults, s.ring.satellites, s.run.steps
    _require(
        f.link_delay_steps < steps,
        f"faults.link_delay_steps: must lie in 0..{steps - 1} (run.steps - 1), got "
        f"{f.link_delay_steps}",
    )
    # a round message late by whole steps would come after its step's exchanges are over
    _require(
        f.link_delay_steps == 0 or controller_spec(s.controller.kind).exchange != Exchange.ROUNDS,
        f"faults.link_delay_steps: must be 0 for {s.controller.kind} (its exchanges all happen "
        f"within one step; a message steps late is a lost one: use link_drop), got "
        f"{f.link_delay_steps}",
    )
    if f.link_loss == "gilbert-elliott":
        try:
            gilbert_elliott_rates(f.link_drop, f.link_burst_steps, f.link_burst_loss)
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
    for row in f.drop_windows:
        _check_drop_window(row)
    for part in f.partitions:
        ok = len(part) >= 3 and 0 <= part[0] <= part[1] and all(i in ids for i in part[2:])
        _require(
            ok,
            f"faults.partitions: each must be [first, last, id, ...] with ids in "
            f"0..{satellites - 1}, got {part}",
        )


def _check_drop_window(row) -> None:
    whole = len(row) in (3, 5) and all(float(v).is_integer() for v in row[:2])
    ok = whole and 0 <= row[0] <= row[1] and 0.0 <= row[2] <= 1.0
    ok = ok and (len(row) == 3 or (row[3] >= 1.0 and 0.0 < row[4] <= 1.0))
    _require(
        ok,
        "faults.drop_windows: each must be [first, last, drop] or [first, last, drop, "
        f"burst_steps >= 1, burst_loss in (0, 1]] with whole steps 0 <= first <= last and "
        f"drop in 0..1, got {row}",
    )
    if len(row) == 5:
        limit = row[4] * row[3] / (row[3] + 1.0)  # gilbert_elliott_rates' reach
        _require(
            row[2] <= limit,
            f"faults.drop_windows: drop must be <= {limit:.4g} with burst_steps = {row[3]:g} "
            f"and burst_loss = {row[4]:g} (longer or lossier bursts reach more), got {row}",
        )


def _check_host_faults(f, steps: int) -> None:
    """The network faults between hosts: hosts from 1 (host 0 is the plant's and the
    orchestrator's: cut, it would stop the clock), steps of the run."""
    spans = [("host_outages", r, 3) for r in f.host_outages]
    spans += [("host_delays", r, 4) for r in f.host_delays]
    for name, row, width in spans:
        whole = len(row) == width and all(float(v).is_integer() for v in row[:3])
        ok = whole and row[0] >= 1 and 0 < row[1] <= row[2] < steps
        ok = ok and (width == 3 or row[3] > 0)
        _require(
            ok,
            f"faults.{name}: each must be [host >= 1, first, last{', delay_ms > 0' * (width == 4)}]"
            f" with 0 < first <= last < run.steps ({steps}) (host 0 holds the plant), got {row}",
        )
    for name in ("host_unplugs", "host_router_restarts"):
        for row in getattr(f, name):
            _require(
                len(row) == 2 and row[0] >= 1 and 0 < row[1] < steps,
                f"faults.{name}: each must be [host >= 1, step] with 0 < step < run.steps "
                f"({steps}) (host 0 holds the plant), got {row}",
            )


def _check_events(s) -> None:
    f, survivors, steps = s.faults, set(survivor_ids(s)), s.run.steps
    _require(
        not f.crashes or not controller_spec(s.controller.kind).central,
        "faults.crashes: agent crashes need a local controller (fd-mpc, dmpc-is), not "
        f"{s.controller.kind}",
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
    both = {d[0] for d in f.deorbits if d} & crashed  # ints (crashed may hold a None)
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
    _check_host_faults(f, steps)
    gone_at_start = sorted(set(range(s.ring.satellites)) - survivors)
    leaves = {d[0]: d[1] for d in f.deorbits}  # sat -> the step it leaves the ring
    for cut in f.link_cuts:  # a link of a satellite gone before the run is no link
        _require(
            cut[0] in survivors and cut[1] in survivors,
            f"faults.link_cuts: sender and receiver must be survivors (deorbited at the start: "
            f"{gone_at_start}), got {cut}",
        )
        early = [i for i in cut[:2] if leaves.get(i, steps) <= cut[2]]
        _require(
            not early,
            f"faults.link_cuts: {early[0] if early else ''} leaves the ring (faults.deorbits) "
            f"before the cut's first step, got {cut}",
        )
    for part in f.partitions:
        _require(
            all(i in survivors for i in part[2:]),
            f"faults.partitions: every id must be a survivor (deorbited at the start: "
            f"{gone_at_start}), got {part}",
        )
        _require(
            any(leaves.get(i, steps) > part[0] for i in part[2:]),
            f"faults.partitions: every id leaves the ring (faults.deorbits) before the "
            f"partition's first step: it cuts off nobody, got {part}",
        )


def parse_epoch(text: str) -> datetime | None:
    for fmt in EPOCH_FORMATS:
        try:
            return datetime.strptime(text, fmt)
        except ValueError:
            pass
    return None


def _check_plant(s) -> None:
    plant, satellites = s.plant, s.ring.satellites
    _require(
        bool(plant.forces),
        'plant.forces: must name a force (two-body alone: ["two-body"]; the central field is '
        "always on, the others add to it), got []",
    )
    _require(
        len(set(plant.forces)) == len(plant.forces),
        f"plant.forces: each force once, got {plant.forces}",
    )
    _require(
        not {"j2", "zonal"} <= set(plant.forces),
        "plant.forces: give either j2 or zonal (J2..J<zonal_degree>), not both",
    )
    epoch = parse_epoch(plant.epoch_utc)
    _require(
        epoch is not None and 1950 <= epoch.year <= 2100,
        f"plant.epoch_utc: must be a UTC time YYYY-MM-DDTHH:MM:SSZ in 1950..2100 (the "
        f"analytic Sun and Moon), got {plant.epoch_utc!r}",
    )
    for row in plant.spacecraft:
        ok = len(row) == 1 + len(CRAFT_FIELDS) and float(row[0]).is_integer()
        ok = ok and 0 <= row[0] < satellites and all(math.isfinite(x) and x > 0 for x in row[1:])
        _require(
            ok,
            f"plant.spacecraft: each must be [sat, {', '.join(CRAFT_FIELDS)}] with sat in "
            f"0..{satellites - 1} and positive values, got {row}",
        )


def _check_guidance(s) -> None:
    _require(
        s.controller.guidance != "mean" or mean_guidance_possible(s),
        "controller.guidance: mean needs zonal terms in plant.forces (j2 or zonal), the zonal "
        "chief (plant.chief auto or zonal) and an inclined orbit (orbit.inclination_deg in "
        f"(0, 180)); got forces {list(s.plant.forces)}, chief {s.plant.chief!r}, inclination "
        f"{s.orbit.inclination_deg:g} deg",
    )


def _check_feedforward(s) -> None:
    chosen = list(s.controller.feedforward)
    if chosen == ["auto"]:
        return
    _require(
        "auto" not in chosen and len(set(chosen)) == len(chosen),
        f'controller.feedforward: ["auto"], or each of drag, srp once, got {chosen}',
    )
    missing = [f for f in chosen if f not in s.plant.forces]
    _require(
        not missing,
        f"controller.feedforward: {', '.join(missing)} not in plant.forces "
        f"{list(s.plant.forces)} (a satellite models only what acts on it)",
    )


def _check_conventions(s) -> None:
    v, o = s.conventions, s.orbit
    _require(
        not uses_zonal_chief(s.plant) or v.chief_period_s == 0.0,
        "conventions.chief_period_s: must be 0 with the zonal chief (plant.chief), which "
        "sets the chief's rate itself",
    )
    kepler = 2.0 * math.pi * math.sqrt((o.earth_radius_m + o.altitude_m) ** 3 / o.mu_m3_s2)
    lo, hi = 0.9 * kepler, 1.1 * kepler
    _require(
        v.chief_period_s == 0.0 or lo <= v.chief_period_s <= hi,
        f"conventions.chief_period_s: must be 0 (Keplerian) or within 10 % of the Keplerian "
        f"period, [{lo:.1f}, {hi:.1f}] s, got {v.chief_period_s!r}",
    )
