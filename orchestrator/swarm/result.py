"""A finished swarm as a result: the same result.json as ``ringmpc run`` (from the plant's
traces), plus what only a swarm has: per-node messaging counts, per-satellite faults, and the
viewer's report."""

from __future__ import annotations

import numpy as np

from ringmpc.messages.names import PATH_CODES, QpPath, Role, RunStatus, ViewerMode
from ringmpc.messages.stats import quantiles
from ringmpc.orchestrator.sim.output import RunOutput
from ringmpc.orchestrator.viewer.observer import viewer_report, warn
from ringmpc.plant.record import Traces


def swarm_faults(swarm, meta: dict) -> dict[int, dict]:
    """Per-satellite fault counters from the agents' reports and the plant's deadline misses."""
    out: dict[int, dict] = {}
    for stats in swarm.stats.values():
        if stats.role == Role.AGENT:
            c = stats.counters
            names = ("dropped", "delayed", "plan_shifted", "plan_sensed", "resent")
            row = {k: c.get(k, 0) for k in names}
            row["rejected"] = sum(c.get("rejected", {}).values())
            out[stats.node] = row
    for sat, misses in zip(meta["ids"], meta["deadline_misses"], strict=True):
        out.setdefault(sat, {})["deadline_misses"] = misses
    for sat in swarm.crashed:
        out.setdefault(sat, {})["crashes"] = 1
    for sat in meta["rejoined"]:  # restarted, and answering at its restart step
        out.setdefault(sat, {})["restarts"] = 1
    return out


def messaging_section(swarm, meta: dict, wall_s: float, traces: Traces | None = None) -> dict:
    """Counts from every node, and the plant's per-step wall time and its phases."""
    per_node = {name: s.counters for name, s in sorted(swarm.stats.items())}
    total = {"messages_sent": 0, "bytes_sent": 0, "rejected": 0, "plan_timeouts": 0}
    for counters in per_node.values():
        total["messages_sent"] += counters.get("messages_sent", 0)
        total["bytes_sent"] += counters.get("bytes_sent", 0)
        total["rejected"] += sum(counters.get("rejected", {}).values())
        total["plan_timeouts"] += counters.get("plan_timeouts", 0)
    steps = max(meta["steps_completed"], 1)
    walls = np.asarray(meta["step_wall_s"], dtype=float) * 1e3  # none: nulls (truths only)
    launched, started, first_truth = swarm.launched_s, swarm.started_s, swarm.first_truth_s
    return {
        "run_id": swarm.run_id,
        "endpoint": swarm.endpoint,
        "secure": swarm.credentials is not None,
        "status": meta["status"],
        "steps_completed": meta["steps_completed"],
        "processes": len(swarm.children),
        "router_processes": sum(c.router for c in swarm.children),
        "nodes_reported": len(per_node),
        **total,
        "messages_per_step": total["messages_sent"] / steps,
        "deadline_misses": int(sum(meta["deadline_misses"])),
        "deadline_misses_per_sat": dict(
            zip(map(str, meta["ids"]), meta["deadline_misses"], strict=True)
        ),
        "fallbacks": int(meta.get("fallbacks", 0)),
        "step_wall_ms": quantiles(walls),
        "step_phases_ms": step_phases(meta, per_node, traces),
        "swarm_wall_time_s": wall_s,
        # from the launch to step 0: the configs (and users), the viewer's exec, the fork
        # server's start if it runs no earlier (its imports and warm-up), the router and our
        # session; then the nodes (forked, connected, ready)
        "startup_s": (first_truth - launched) if first_truth else None,
        # `ringmpc swarm`: from the command's start (its imports and checks come first)
        "startup_from_command_s": (
            (first_truth - swarm.commanded_s)
            if first_truth and swarm.commanded_s is not None
            else None
        ),
        "startup_phases_s": {
            "server_and_router": (started - launched) if started is not None else None,
            "nodes": (first_truth - started) if first_truth else None,
        },
        "stepping_s": float(np.sum(walls)) / 1e3 if walls.size else None,
        "nodes": per_node,
        "routers": {c.name: c.usage for c in swarm.children if c.router and c.usage},
        "orchestrator": swarm.own_counters,
    }


def step_phases(meta: dict, per_node: dict, traces: Traces | None) -> dict:
    """Where a step's wall time goes (ms, median / p95 / max over the steps):

    - ``plant_prepare``: the plant builds the truth and the sensing;
    - ``plant_publish``: it puts them (the node's puts, not their delivery);
    - ``waiting_on_commands``: from its last put to the step's last command in: the agents'
      work and the hops, seen from the plant;
    - ``plant_integrate``: it applies the commands and integrates one step;
    - ``agents_decide``: the slowest agent's decision of the step (the controller's call), and
      ``agents_decide_total`` all of the step's decisions, from the commands;
    - ``agents_plan_wait``: per agent, sensing in to decision start (waiting for neighbors'
      plans), the median and the worst p95 and max over the agents.
    """
    phases = np.asarray(meta.get("phase_s") or np.zeros((0, 3)), dtype=float).reshape(-1, 3)
    n = phases.shape[0]
    publish = np.asarray(meta.get("publish_s") or np.zeros(n), dtype=float)[:n]
    out = {
        "plant_prepare": quantiles(phases[:, 0] * 1e3),
        "plant_publish": quantiles(publish * 1e3),
        "waiting_on_commands": quantiles(np.maximum(phases[:, 1] - publish, 0.0) * 1e3),
        "plant_integrate": quantiles(phases[:, 2] * 1e3),
    }
    if traces is not None and n:
        solve = traces.solve_s[:n]
        out["agents_decide"] = quantiles(solve.max(axis=1) * 1e3)
        out["agents_decide_total"] = quantiles(solve.sum(axis=1) * 1e3)
    waits = [c["plan_wait_ms"] for c in per_node.values() if "plan_wait_ms" in c]
    if waits:
        out["agents_plan_wait"] = {
            "median": float(np.median([w["median"] for w in waits])),
            "p95": float(max(w["p95"] for w in waits)),
            "max": float(max(w["max"] for w in waits)),
        }
    return out


# result.json's run-wide fault counters that the plant alone counts: its counter of each
PLANT_RUN_COUNTERS = {
    "plant_asked_again": "asked_again",  # steps published again
    "late_commands": "late_commands",  # answers that came twice
    "restarts_missed": "restarts_missed",
    # live agents that answered nothing for so long that they were waited for briefly
    # (plant/protocol.py QUIET_AFTER_MISSES)
    "quiet_agents": "quiet_agents",
}


def swarm_output(swarm, traces, meta: dict, wall_s: float, run=None) -> RunOutput:
    """The run's output as ``ringmpc run`` has it, with the swarm's fault counts; ``run``:
    the scenario as flown (with faults injected live), by default the swarm's."""
    meta["fallbacks"] = int(np.sum(traces.qp_path == PATH_CODES[QpPath.FALLBACK]))
    plant = meta.get("counters", {})
    run_faults = {"router_restarts": swarm.router_restarts} | {
        name: int(plant.get(counter, 0)) for name, counter in PLANT_RUN_COUNTERS.items()
    }
    run = swarm.run if run is None else run
    faults = swarm_faults(swarm, meta)
    return RunOutput(
        run, list(run.deorbited), traces, wall_s, meta["rhs_evaluations"], faults, run_faults
    )


def viewer_section(swarm, meta: dict, status: str) -> dict:
    """The viewer's report; a recording that stopped early is caught by its step count."""
    mode = swarm.options.viewer
    viewer_stats = swarm.stats.get(f"{Role.VIEWER}-0")
    logged = viewer_stats.counters.get("truths", 0) if viewer_stats is not None else 0
    expected = meta["steps_completed"] + (status == RunStatus.COMPLETE)  # and the final state
    failure = swarm.viewer_failure
    if failure is None and mode != ViewerMode.NONE and logged < expected:
        failure = f"the recording stopped after {logged} of {expected} steps"
        warn("ringmpc swarm", failure)
    return viewer_report(mode, failure, logged, expected, swarm.viewer.save_path)


def traces_from_truths(swarm, status: str) -> tuple[Traces, dict] | None:
    """The plant died without writing its traces: the steps the orchestrator saw, from the
    truths it received (states only: the commands went to the plant), and a plant-like meta.
    None if no step was seen."""
    truths = swarm.follower.truths
    if not truths:
        return None
    ids = list(swarm.run.survivors)
    col = {sat: k for k, sat in enumerate(ids)}
    steps = max(truths)  # steps completed: the state after the last one is its truth
    traces = Traces(ids, steps)
    traces.cyl[:] = traces.eci_m[:] = np.nan  # a step or a satellite never seen stays unknown
    for k, truth in sorted(truths.items()):
        rows = [col[sat] for sat in truth.ids]
        traces.cyl[k, rows], traces.eci_m[k, rows] = truth.cyl, truth.eci_m
        traces.active[k] = np.isin(ids, truth.ids)
    meta = {
        "ids": ids, "steps": steps, "steps_completed": steps, "status": status,
        "deadline_misses": [0] * len(ids), "rejoined": [], "step_wall_s": [],
        "rhs_evaluations": 0, "counters": {},
    }  # fmt: skip
    return traces, meta


PLANT_COUNTED = ("deadline_misses", "restarts")  # per satellite, known to the plant alone


def unknown_commands(result: dict) -> dict:
    """What a result built from truths alone cannot know (the commands, and what only the
    plant counted), said so with nulls instead of made-up zeros."""
    result["total_input"] = result["delta_v_m_s"] = None
    result["commands_known"] = False
    result |= dict.fromkeys(("optimization_time_s", "plans_missing", "plant_rhs_evaluations"))
    result["qp"] = dict.fromkeys(result["qp"])  # solves, times, fallbacks and paths: unknown
    for row in result.get("shell", {}).get("per_plane_metrics", ()):
        row["total_input"] = row["delta_v_m_s"] = None
    if "station_keeping" in result:  # its delta-v from the commands, drag's from every state
        keeping = result["station_keeping"]
        keeping |= dict.fromkeys(k for k in keeping if k != "from_step")
    faults = result["faults"]
    for row in (faults["total"], *faults["per_sat"].values()):
        row.update(dict.fromkeys(PLANT_COUNTED))
    faults.update(dict.fromkeys(PLANT_RUN_COUNTERS))
    if "messaging" in result:
        result["messaging"] |= dict.fromkeys(
            ("deadline_misses", "deadline_misses_per_sat", "fallbacks")
        )
    return result


def hosts_section(swarm, meta: dict, traces: Traces) -> dict | None:
    """--netns-hosts: per host its namespace, address and satellites, the network faults done
    to it, and what they cost: its satellites' commands that missed the deadline, the
    neighbor plans its agents did without, the agents that fell back to sensed states; per
    outage the steps and the plant's wall time from the link's return to the first step with
    every one of its commands in time again (its reconnection)."""
    cluster = swarm.cluster
    if cluster is None:
        return None
    steps = meta["steps_completed"]
    missing = traces.qp_path[:steps] == PATH_CODES[QpPath.MISSING]
    col = {sat: c for c, sat in enumerate(traces.ids)}
    walls = meta["step_wall_s"]
    outages = swarm.scenario.faults.host_outages
    out = {}
    for host in cluster.hosts:
        sats = list(swarm.nodes.carried_by(host.index))
        agents = [swarm.stats[f"agent-{s}"].counters for s in sats if f"agent-{s}" in swarm.stats]
        rows = [col[s] for s in sats]
        events = [{k: v for k, v in e.items() if k != "at_s"}
                  for e in swarm.faults.host_events if e["host"] == host.index]  # fmt: skip
        row = {
            "netns": host.netns,
            "address": host.address,
            "router": host.router,
            "satellites": sats,
            "faults": events,
            "commands_missed": int(missing[:, rows].sum()) if rows else 0,
            "steps_with_a_miss": int(missing[:, rows].any(axis=1).sum()) if rows else 0,
            "plans_missing": sum(int(c.get("plans_missing", 0)) for c in agents),
            "agents_fell_back": sum(int(c.get("plan_sensed", 0)) > 0 for c in agents),
            "agents_reported": len(agents),
        }
        recoveries = []
        for h, _first, last in outages:
            if h != host.index or not rows:
                continue
            back = last + 1
            late = [k for k in range(back, steps) if missing[k, rows].any()]
            ok = next((k for k in range(back, steps) if not missing[k, rows].any()), None)
            recoveries.append({
                "up_at_step": back, "in_time_from_step": ok,
                "steps": None if ok is None else ok - back,
                "reconnect_s": None if ok is None else float(sum(walls[back:ok])),
                "late_steps_after": len(late),
            })  # fmt: skip
        if recoveries:
            row["recoveries"] = recoveries
        out[str(host.index)] = row
    return out
