"""result.json's JSON Schema and traces.csv's columns, each field with its unit and meaning:
the one description that ``ringmpc schema --result`` prints (docs/result.schema.json), that
docs/RESULTS.md is generated from, and that the tests validate every kind of run against (in
process, swarm, partial, failed). A field the writers add without a line here fails them.

RESULT_VERSION counts result.json's layout: a sweep resumed over a result of another version
runs it again (orchestrator/experiments/sweep.py)."""

from __future__ import annotations

import json

from ringmpc.messages.names import QpPath, Role, RunStatus, ViewerMode

RESULT_VERSION = 1
# what only the plant counts: null in a result built from the truths (its traces lost)
PLANT_COUNTED = ("deadline_misses", "restarts")
DIALECT = "https://json-schema.org/draft/2020-12/schema"


def num(text: str, unit: str | None = None, null: bool = False) -> dict:
    """A number (``null`` too when a partial run may not have it)."""
    return _leaf(["number", "null"] if null else "number", text, unit)


def count(text: str, null: bool = False) -> dict:
    return _leaf(["integer", "null"] if null else "integer", text, None) | {"minimum": 0}


def text(description: str, null: bool = False, enum=None) -> dict:
    out = _leaf(["string", "null"] if null else "string", description, None)
    return out | ({"enum": list(enum)} if enum else {})


def flag(description: str) -> dict:
    return _leaf("boolean", description, None)


def ints(description: str) -> dict:
    return {"type": "array", "items": {"type": "integer"}, "description": description}


def table(description: str, null: bool = False) -> dict:
    """An object whose keys are not fixed (per node, per satellite, free-form settings)."""
    return {"type": ["object", "null"] if null else "object", "description": description}


def section(description: str, fields: dict, required=(), null: bool = False) -> dict:
    """An object with these fields only (``required``: those always there)."""
    return {
        "type": ["object", "null"] if null else "object",
        "description": description,
        "properties": fields,
        "required": list(required),
        "additionalProperties": False,
    }


def _leaf(kind, description: str, unit: str | None) -> dict:
    out = {"type": kind, "description": description}
    if unit:
        out["x-unit"] = unit
    return out


def mean_max(what: str, unit: str, null: bool = False) -> dict:
    return section(
        f"{what}: mean and max over the satellites",
        {"mean": num("mean", unit), "max": num("max", unit)},
        ("mean", "max"),
        null,
    )


def quantiles(what: str, unit: str) -> dict:
    """median / p95 / max, each null when there was nothing to count."""
    fields = {k: num(k, unit, null=True) for k in ("median", "p95", "max")}
    return section(f"{what}: median, p95 and max", fields, tuple(fields))


FAULT_COUNTERS = {
    "dropped": "messages lost on a link (the fault model's drops and cuts)",
    "delayed": "messages held back by the link delay",
    "rejected": "messages refused on decoding or as not the sender's (wrong key, schema, size)",
    "plan_shifted": "steps that used a neighbor's older plan shifted forward",
    "plan_sensed": "steps that fell back to a neighbor's sensed state (no plan fresh enough)",
    "deadline_misses": "commands that missed the plant's step deadline (the swarm)",
    "crashes": "times the satellite's process died (scheduled or not)",
    "restarts": "times it was restarted and answered again",
    "resent": "messages sent again on the plant's re-ask",
}

POSITION_ERROR = mean_max(
    "the final spacing error |D_i - D_bar| (D_i: a satellite's mean distance to its two ring "
    "neighbours; D_bar: the chord of an equally spaced ring of the survivors)",
    "km",
)
HISTORY = section(
    "the mean spacing error every 25 steps and at the end (how fast the ring converges)",
    {
        "steps": ints("the steps sampled"),
        "mean": {
            "type": "array",
            "items": {"type": "number"},
            "x-unit": "km",
            "description": "the mean spacing error at each of those steps (km)",
        },
    },  # fmt: skip
    ("steps", "mean"),
)

QP = section(
    "the controllers' QP solves (CentMPC: one joint QP a step; the others: one per satellite "
    "and step); every field null when the commands are unknown (commands_known false)",
    {
        "solves": count("QPs solved", null=True),
        "median_ms": num("median solve time", "ms", null=True),
        "p95_ms": num("p95 solve time", "ms", null=True),
        "max_ms": num("longest solve", "ms", null=True),
        "failures": count("solves that fell back (no solution in time)", null=True),
        "paths": section(
            "solves per path taken",
            {p.value: count(p.value) for p in QpPath},
            tuple(QpPath),
            null=True,
        ),
    },
    ("solves", "median_ms", "p95_ms", "max_ms", "failures", "paths"),
)

FAULTS = {
    "type": "object",
    "description": "fault counters: the link model flown, the totals and per satellite; the "
    "swarm adds its run-wide counters",
    "properties": {
        "model": table("the link fault model as flown (messages.links)"),
        "total": section(
            "each counter summed over the satellites",
            {k: count(v, null=k in PLANT_COUNTED) for k, v in FAULT_COUNTERS.items()},
            tuple(FAULT_COUNTERS),
        ),
        "per_sat": table("per satellite id (a string): the same counters"),
        "router_restarts": count("routers restarted by the fault schedule (the swarm)"),
        "plant_asked_again": count("steps the plant published again to missing agents", null=True),
        "late_commands": count("commands that came after a re-ask had been answered", null=True),
        "restarts_missed": count(
            "scheduled restarts whose satellite never answered again", null=True
        ),
        "quiet_agents": count(
            "times a live satellite's controller turned quiet: no command for 10 steps in a "
            "row, then waited for only a tenth of the deadline until a command or a new token "
            "of it came (a forged token, a stuck node)",
            null=True,
        ),
    },
    "required": ["model", "total", "per_sat"],
    "additionalProperties": False,
}

STATION_KEEPING = section(
    "beyond two-body: what holding the ring costs over the run's last quarter, and drag's share",
    {
        "from_step": count("the first step of the last quarter"),
        "delta_v_m_s_per_sat_year": num(
            "the last quarter's delta-v per satellite and year", "m/s per satellite-year", True
        ),
        "drag_delta_v_m_s": num("what drag alone took from the ring over the run", "m/s", True),
        "drag_m_s_per_sat_year": num(
            "drag's delta-v in the last quarter per satellite and year",
            "m/s per satellite-year",
            True,
        ),
    },
    ("from_step", "delta_v_m_s_per_sat_year"),
)

MEAN_ELEMENTS = section(
    "under mean guidance: the spacing error in the mean states the controllers were told",
    {"position_error_km": POSITION_ERROR, "position_error_history_km": HISTORY},
    ("position_error_km", "position_error_history_km"),
)

_LINK_STATES = ("direct", "relayed", "unreachable")
LINKS = section(
    "geometric links: what each satellite's sensing named",
    {
        "model": text("the link model", enum=("geometric",)),
        "relays": text("who relays (docs/LINK_GEOMETRY.md)"),
        "range_loss": text("the range loss model"),
        "links": section(
            "links named over the run, by state",
            {k: count(k) for k in _LINK_STATES},
            _LINK_STATES,
        ),
        "per_step": section(
            "links named per step, by state (mean)",
            {k: num(k) for k in _LINK_STATES},
            _LINK_STATES,
        ),
        "unreachable_steps": count("steps with a neighbour out of sight"),
    },
    ("model", "relays", "range_loss", "links", "per_step", "unreachable_steps"),
)

COOP = section(
    "rounds controllers (dmpc-coop, a plugin's): the exchanges a satellite took per step",
    {
        "iterations": count("the cap on exchanges a step"),
        "tolerance": num("dmpc-coop's stopping tolerance", "rad"),
        "rounds_per_step": section(
            "exchanges per satellite and step",
            {"mean": num("mean"), "median": num("median"), "p95": num("p95"), "max": count("max")},
            ("mean", "median", "p95", "max"),
        ),
        "stopped_early": num("the share of decisions that stopped before the cap", "fraction"),
        "residual_rad": quantiles("the residual the last update saw (dmpc-coop)", "rad"),
    },
    ("iterations",),
)

SHELL = section(
    "a Walker shell: its geometry and each plane's metrics",
    {
        "walker": text("Walker notation, i: t/p/f"),
        "planes": count("orbital planes"),
        "per_plane": count("satellites per plane"),
        "phasing": count("Walker phasing f"),
        "raan_spread_deg": num("the RAAN spread of the planes", "deg"),
        "failures": text("where deorbits fall (the shell or each plane)"),
        "per_plane_metrics": {
            "type": "array",
            "description": "per plane: survivors, spacing error, inputs",
            "items": section(
                "one plane",
                {
                    "plane": count("plane index"),
                    "survivors": count("satellites left"),
                    "position_error_km": mean_max(
                        "the plane's spacing error (null: fewer than 2 left)", "km", null=True
                    ),
                    "total_input": num("the plane's total input", "m/s^2", null=True),
                    "delta_v_m_s": num("the plane's delta-v", "m/s", null=True),
                },
                ("plane", "survivors", "position_error_km", "total_input", "delta_v_m_s"),
            ),
        },
    },
    ("walker", "planes", "per_plane", "phasing", "raan_spread_deg", "failures"),
)

VIEWER = section(
    "the Rerun viewer's report (an observer: its failure never fails the run)",
    {
        "mode": text("--viewer", enum=tuple(ViewerMode)),
        "status": text("off, ok or failed", enum=("off", "ok", RunStatus.FAILED)),
        "reason": text("why it failed", null=True),
        "recording": text("the recording's path (.rrd)", null=True),
        "steps_logged": count("truths logged"),
        "recording_complete": flag("every step's truth is in the recording"),
    },
    ("mode", "status"),
)

STARTUP_PHASES = section(
    "the start-up's parts",
    {
        "server_and_router": num("the fork server and the router", "s", null=True),
        "nodes": num("the nodes: forked, connected, ready", "s", null=True),
    },
    ("server_and_router", "nodes"),
)

MESSAGING = {
    "type": "object",
    "description": "the swarm: how it ended, its processes, messages and time",
    "properties": {
        "run_id": text("the run's id (its Zenoh key prefix: ringmpc/<run_id>/...)"),
        "endpoint": text("the router endpoint the run used"),
        "secure": flag("per-run users and an access-control list (--secure)"),
        "status": text(
            "how the run ended: complete, interrupted, not ready, orchestrator gone, failed, "
            "'failed: <process> <how> at step N' or 'plant <how>'"
        ),
        "steps_completed": count("steps the plant completed"),
        "processes": count("OS processes started"),
        "router_processes": count("router processes among them"),
        "nodes_reported": count("nodes whose counters came back"),
        "messages_sent": count("messages sent by every node"),
        "bytes_sent": count("bytes sent by every node"),
        "rejected": count("messages refused by every node"),
        "plan_timeouts": count("plan waits that ran out"),
        "messages_per_step": num("messages sent per completed step"),
        "deadline_misses": count("commands that missed the step deadline", null=True),
        "deadline_misses_per_sat": table("per satellite id (a string): its misses", null=True),
        "fallbacks": count("commands from the fallback path", null=True),
        "step_wall_ms": quantiles("the plant's wall time a step", "ms"),
        "step_phases_ms": table(
            "where a step's wall time goes, each a median/p95/max in ms: plant_prepare, "
            "plant_publish, waiting_on_commands, plant_integrate, agents_decide, "
            "agents_decide_total, agents_plan_wait"
        ),
        "swarm_wall_time_s": num("the swarm's wall time", "s"),
        "startup_s": num("from the launch to step 0", "s", null=True),
        "startup_from_command_s": num("from the command's start to step 0", "s", null=True),
        "startup_phases_s": STARTUP_PHASES,
        "stepping_s": num("the plant's wall time over the steps", "s", null=True),
        "nodes": table("per node (agent-<id>, plant, viewer-0, ...): its counters"),
        "routers": table("per router process: cpu_s, max_rss_mb, pss_mb"),
        "orchestrator": table("the orchestrator's own counters"),
    },
    "required": ["run_id", "status", "steps_completed", "processes", "deadline_misses"],
    "additionalProperties": False,
}

DEATH = section(
    "a process that died unplanned",
    {
        "process": text(
            "its name: agent-<id>, agent-<id>-restarted, agents-<a>-<b>, central, plant, "
            "router, router-host-<i>"
        ),
        "role": text(
            "agent, central, router or plant",
            enum=(Role.AGENT, Role.CENTRAL, "router", Role.PLANT),
        ),
        "satellites": ints("the satellites it hosted or carried (none: the plant)"),
        "host": count("the host it ran on (--hosts, --netns-hosts; 0 with one)"),
        "exit": text("'exited with status N', 'killed by SIG...' or 'panicked (...)'"),
        "step": count("the last step the orchestrator saw"),
        "log": text("its log file"),
        "said": text("its log's last line: what failed, in its words", null=True),
    },
    ("process", "role", "satellites", "exit", "step"),
)

DEGRADED = section(
    "why a complete swarm is complete-degraded: deadline misses above the threshold",
    {
        "deadline_misses": count("commands that missed"),
        "commands_due": count("commands due"),
        "share": num("misses / due", "fraction"),
        "threshold": num("the share above which a run is degraded", "fraction"),
    },
    ("deadline_misses", "commands_due", "share", "threshold"),
)

INJECTIONS = section(
    "faults injected live (ringmpc inject): accepted, refused, and the faults flown",
    {
        "accepted": {
            "type": "array",
            "items": {"type": "object"},
            "description": "each fault with came_at_step and its text",
        },  # fmt: skip
        "refused": {
            "type": "array",
            "items": {"type": "object"},
            "description": "each fault with came_at_step and why",
        },  # fmt: skip
        "faults": table("the scenario's faults fields as flown"),
        "replay": text("replay.toml: the scenario that flies the run again bit for bit"),
    },
    ("accepted", "refused", "faults"),
)

ALWAYS: dict = {  # in every result.json
    "result_version": count(f"result.json's layout version ({RESULT_VERSION})"),
    "controller": text("the controller that flew (ringmpc controllers)"),
    "neighbors": count("p: the neighbours each satellite knows"),
    "seed": count("the ring's seed (which satellites deorbit)"),
    "satellites": count("satellites before the deorbits"),
    "deorbited": ints("every deorbited satellite, at the start and during the run"),
    "deorbited_mid_run": {
        "type": "array",
        "items": {"type": "array", "items": {"type": "integer"}},
        "description": "[satellite, step] of each deorbit during the run",
    },
    "survivors": ints("the ring's satellites at the end"),
    "steps": count("steps simulated (a stopped swarm has fewer than asked)"),
    "dt_s": num("the control step", "s"),
    "position_error_km": POSITION_ERROR,
    "position_error_history_km": HISTORY,
    "total_input": num(
        "the paper's input index: sum of |a|_1 over satellites and steps (null: unknown)",
        "m/s^2",
        null=True,
    ),
    "delta_v_m_s": num("sum of |a|_2 dt over satellites and steps", "m/s", null=True),
    "optimization_time_s": num("the QP time summed over the steps", "s", null=True),
    "wall_time_s": num("the run's wall time", "s"),
    "qp": QP,
    "plans_missing": count("neighbour plans the agents did without", null=True),
    "faults": FAULTS,
    "plant_rhs_evaluations": count("the plant integrator's right-hand-side calls", null=True),
    "scenario": table("the scenario as flown: a scenario file's fields (docs/SCENARIO.md)"),
    "guidance": text("what the controllers were told", enum=("osculating", "mean")),
}
SOMETIMES: dict = {  # the sections of some runs
    "viewer": VIEWER,  # ringmpc run and swarm: not a sweep's runs
    "sweep_scenario": count("a sweep's run: its scenario index j (ringmpc sweep, links)"),
    "preset": text("the preset that set the scenario's defaults (ringmpc presets)"),
    "station_keeping": STATION_KEEPING,
    "mean_elements": MEAN_ELEMENTS,
    "links": LINKS,
    "coop": COOP,
    "shell": SHELL,
    # the swarm's
    "messaging": MESSAGING,
    "complete": flag("the swarm flew every step"),
    "hosts": table("--netns-hosts: per host its namespace, satellites, faults and their cost"),
    "injections": INJECTIONS,
    "interrupted_by": text("the signal that stopped the run", enum=("SIGINT", "SIGTERM")),
    "status": text(
        "the swarm's status when it is not messaging.status's own (a death, "
        "complete-degraded, the plant's death)"
    ),  # fmt: skip
    "degraded": DEGRADED,
    "deaths": {"type": "array", "items": DEATH, "description": "processes that died unplanned"},
    "fork_server_lost_at_step": count(
        "the step at which the fork server died (later nodes were exec'ed)"
    ),  # fmt: skip
    "traces_from": text(
        "where the traces came from when the plant wrote none", enum=("orchestrator truths",)
    ),  # fmt: skip
    "commands_known": flag("false: the commands died with the plant (inputs unknown)"),
    "traces_csv": text("traces.csv not written, and why (a full disk)"),
}

FIELDS = ALWAYS | SOMETIMES
REQUIRED = tuple(ALWAYS)


def result_schema() -> dict:
    return {
        "$schema": DIALECT,
        "title": "ringmpc result.json",
        "description": "One run's result: ringmpc run and ringmpc swarm write it in the run "
        "folder beside traces.csv (docs/RESULTS.md).",
        "type": "object",
        "properties": FIELDS,
        "required": list(REQUIRED),
        "additionalProperties": False,
    }


def schema_text() -> str:
    return json.dumps(result_schema(), indent=2) + "\n"


# traces.csv: one row per step and satellite (the final state's row has no command)
TRACE_FIELDS = {
    "step": ("", "the step k (0 .. steps; the last row holds the final state)"),
    "t_s": ("s", "k dt"),
    "sat": ("", "the satellite id"),
    "rho_m": ("m", "radial offset from the reference orbit (cylindrical)"),
    "theta_rad": ("rad", "argument of latitude on the reference orbit"),
    "z_m": ("m", "cross-track offset"),
    "rho_dot_m_s": ("m/s", "radial rate"),
    "theta_dot_rad_s": ("rad/s", "angular rate"),
    "z_dot_m_s": ("m/s", "cross-track rate"),
    "x_eci_m": ("m", "ECI position x (the plant's inertial frame)"),
    "y_eci_m": ("m", "ECI position y"),
    "z_eci_m": ("m", "ECI position z"),
    "vx_eci_m_s": ("m/s", "ECI velocity x"),
    "vy_eci_m_s": ("m/s", "ECI velocity y"),
    "vz_eci_m_s": ("m/s", "ECI velocity z"),
    "a_rho_m_s2": ("m/s^2", "the command's radial acceleration (held over the step)"),
    "a_t_m_s2": ("m/s^2", "its along-track acceleration"),
    "a_z_m_s2": ("m/s^2", "its cross-track acceleration"),
    "setpoint_theta_rad": ("rad", "the angle the satellite steered to"),
    "solve_ms": ("ms", "its decision's time (CentMPC: the joint QP's)"),
    "qp_path": ("", "the path taken: " + ", ".join(QpPath)),
    "plans_missing": ("", "neighbour plans it did without this step"),
    "rounds": ("", "exchanges taken this step (rounds controllers; 0 for the others)"),
    "residual_rad": ("rad", "the residual its last update saw (dmpc-coop; NaN otherwise)"),
}


def _type_text(field: dict) -> str:
    kind = field.get("type", "object")
    kinds = kind if isinstance(kind, list) else [kind]
    out = " or ".join(kinds)
    if "enum" in field:
        out += ": " + ", ".join(f"`{v}`" for v in field["enum"])
    return out


def _rows(fields: dict, required, prefix: str = "") -> list[str]:
    rows = []
    for name, field in fields.items():
        path = f"{prefix}{name}"
        need = "yes" if name in required else ""
        unit = field.get("x-unit", "")
        desc = field.get("description", "").replace("|", "\\|")
        rows.append(f"| `{path}` | {_type_text(field)} | {unit} | {need} | {desc} |")
        if "properties" in field:
            rows += _rows(field["properties"], field.get("required", ()), f"{path}.")
        items = field.get("items", {})
        if isinstance(items, dict) and "properties" in items:
            rows += _rows(items["properties"], items.get("required", ()), f"{path}[].")
    return rows


def reference_markdown() -> str:
    """docs/RESULTS.md: every result.json field and traces.csv column with its unit."""
    head = [
        "# Run results: result.json and traces.csv",
        "",
        "<!-- Generated by `ringmpc schema --result --markdown`; do not edit by hand. -->",
        "",
        "**In short:** every run folder (`ringmpc run`, `ringmpc swarm`, each run of a",
        "sweep) holds `result.json`, the run's summary, and `traces.csv`, one row per step",
        "and satellite. Both are written atomically: a folder that has them is whole.",
        "result.json follows a JSON Schema, [result.schema.json](result.schema.json)",
        f"(layout version {RESULT_VERSION}; `ringmpc schema --result` prints it), which the",
        "tests check every kind of run against. A value a partial run does not have is",
        "`null`, never 0. Read both from Python with `ringmpc.load(folder)`",
        "([Python API](PYTHON_API.md)).",
        "",
        "## result.json",
        "",
        "The fields of every result come first, then the sections some runs add: the swarm's, a",
        "shell's, geometric links', a failed or partial run's.",
        "",
        "| field | type | unit | always | meaning |",
        "|---|---|---|---|---|",
    ]
    body = _rows(FIELDS, REQUIRED)
    tail = [
        "",
        "## traces.csv",
        "",
        "One row per step k and satellite, the state at the start of step k and the command",
        "the plant applied over it; the last step's rows hold the final state (no command).",
        "",
        "| column | unit | meaning |",
        "|---|---|---|",
        *[f"| `{name}` | {unit} | {desc} |" for name, (unit, desc) in TRACE_FIELDS.items()],
        "",
    ]
    return "\n".join(head + body + tail)
