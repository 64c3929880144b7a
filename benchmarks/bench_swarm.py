"""The paper's 35-agent 400-step swarm against the same run in one process (one script).

Reports, side by side: both wall times and their ratio, the swarm's start-up (from `ringmpc
swarm`'s start to step 0, the median of 1-step runs of the command itself, and from the launch
of the swarm this script runs) and stepping time, per-step wall time against the in-process
step and its phases (the plant's preparing, publishing, waiting on commands and integrating;
the agents' decisions and their waits for plans), messages and bytes per step (put, and
delivered to the nodes), per process kind (agent, plant, viewer, router, and the
orchestrator's own helpers: the fork server and its resource tracker) CPU seconds, peak RSS
and PSS, with the tree's PSS, and the agents' controller set-up time and how many built their
own model (0: all inherited the server's). ``cpu_per_step`` puts the step on the cores: each
kind's CPU per step, the agents' split into their decisions and the rest (messaging, event
loops, Zenoh's threads), the step the cores allow at full use (the tree's CPU over the cores)
and the CPU a step may use to meet the step target.
The targets are issue 13's (docs/PERFORMANCE.md, "Where a step's time goes").

``--profile DIR``: every node of the 400-step swarm runs under cProfile (its main thread; the
profiler slows it, so the times of such a run are not the benchmark's) and writes
DIR/<module>-<pid>.prof (the exec'ed viewer: <module>-cold.prof); the output then adds the
agents' heaviest functions, summed over the agents, per agent and step. The 1-step command
that measures the start-up runs unprofiled.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import emit  # noqa: E402

from ringmpc.messages.procfs import proc_stat, pss_mb  # noqa: E402
from ringmpc.orchestrator.scenario import Scenario  # noqa: E402
from ringmpc.orchestrator.sim.runner import run_in_process  # noqa: E402
from ringmpc.orchestrator.swarm.launcher import PROFILE_ENV  # noqa: E402
from ringmpc.orchestrator.swarm.supervisor import SwarmOptions, run_swarm  # noqa: E402

TARGETS = {
    "ratio": 2.0,
    "swarm_startup_s": 2.0,
    "step_ratio": 1.5,
    "agent_pss_mb": 40.0,
    "router_pss_mb": 100.0,
    "tree_pss_mb": 2048.0,
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--controller", default="dmpc-is")
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--viewer", default="save", help="none | save (the default of ringmpc swarm)")
    ap.add_argument("--iterations", type=int, default=10, help="dmpc-coop: exchanges per step")
    ap.add_argument("--profile", type=Path, metavar="DIR", help="profile every node into DIR")
    ap.add_argument(
        "--agents-per-process", type=int, default=1, metavar="K",
        help="agents hosted per process (1, the default: every spacecraft its own process)",
    )  # fmt: skip
    ap.add_argument(
        "--startup-runs", type=int, default=3, metavar="N",
        help="1-step `ringmpc swarm` runs that measure the start-up (their median is reported)",
    )  # fmt: skip
    args = ap.parse_args()
    if args.startup_runs < 1:
        ap.error(f"--startup-runs: expected an integer >= 1, got {args.startup_runs}")
    if args.profile is not None:
        args.profile.mkdir(parents=True, exist_ok=True)
        os.environ[PROFILE_ENV] = str(args.profile.resolve())
    scenario = (
        Scenario()
        .replace("controller", kind=args.controller, iterations=args.iterations)
        .replace("run", steps=args.steps)
    )
    inproc = run_in_process(scenario)
    with tempfile.TemporaryDirectory() as tmp:
        options = SwarmOptions(viewer=args.viewer, agents_per_process=args.agents_per_process)
        result = run_swarm(scenario, Path(tmp) / "swarm", options)
        helpers = [pss_mb(pid) for pid in _children_of(os.getpid())]  # the fork server, ...
    command = _command_startup(args)
    msg = result["messaging"]
    usage = msg["nodes"] | msg["routers"]
    processes = _per_process(usage)
    kinds = {}
    for kind in ("agent", "central", "plant", "viewer", "router"):
        rows = [u for name, u in processes.items() if name.split("-")[0] == kind]
        if rows:
            kinds[kind] = {
                "processes": len(rows),
                **{
                    k: _spread(rows, k)
                    for k in ("cpu_s", "cpu_main_thread_s", "max_rss_mb", "pss_mb")
                },
            }
    if "agent" in kinds:  # how each agent came by its controller (the warm server's model?)
        agents = [u for name, u in usage.items() if name.split("-")[0] == "agent"]
        kinds["agent"]["controller_setup_s"] = _spread(agents, "controller_setup_s")
        kinds["agent"]["models_built"] = sum(u.get("model_built", 0) for u in agents)
    own = pss_mb("self")
    tree = sum(u["pss_mb"] or 0.0 for u in processes.values()) + own + sum(h or 0 for h in helpers)
    in_step_ms = inproc.wall_time_s / args.steps * 1e3
    same = np.isclose(result["position_error_km"]["mean"], _pe(inproc), rtol=1e-9)
    measured = {
        "ratio": msg["swarm_wall_time_s"] / inproc.wall_time_s,
        "swarm_startup_s": command["startup_from_command_s"],
        "step_ratio": msg["step_wall_ms"]["median"] / in_step_ms,
        "agent_pss_mb": kinds.get("agent", {}).get("pss_mb", {}).get("max"),
        "router_pss_mb": kinds["router"]["pss_mb"]["max"],
        "tree_pss_mb": tree,
    }
    emit(
        {
            "benchmark": "swarm_vs_in_process",
            "controller": args.controller,
            "iterations": args.iterations if args.controller == "dmpc-coop" else None,
            "viewer": args.viewer,
            "agents_per_process": args.agents_per_process,
            "satellites": len(inproc.traces.ids),
            "steps": args.steps,
            "in_process_wall_s": inproc.wall_time_s,
            "swarm_wall_s": msg["swarm_wall_time_s"],
            "swarm_stepping_s": msg["stepping_s"],
            "in_process_step_ms": in_step_ms,
            "swarm_startup_from_launch_s": msg["startup_s"],
            "swarm_startup_phases_s": msg["startup_phases_s"],
            "command": command,
            "swarm_step_wall_ms": msg["step_wall_ms"],
            "swarm_step_phases_ms": msg["step_phases_ms"],
            "messages_per_step": msg["messages_per_step"],
            # what the nodes received (the router's copies to each subscriber), per step
            "deliveries_per_step": sum(c.get("messages_received", 0) for c in msg["nodes"].values())
            / args.steps,
            "bytes_per_step": msg["bytes_sent"] / args.steps,
            "deadline_misses": msg["deadline_misses"],
            "processes": msg["processes"],
            "per_kind": kinds,
            "orchestrator_pss_mb": own,
            "fork_server_and_helpers_pss_mb": helpers,
            "same_result_as_in_process": bool(same),
            "cpu_per_step": _cpu_per_step(kinds, args.steps, in_step_ms, msg["step_phases_ms"]),
            "measured": measured,
            "targets": TARGETS,
            "met": {k: v is not None and v <= TARGETS[k] for k, v in measured.items()},
            "agent_profile": None if args.profile is None else _heaviest(args.profile, args.steps),
        }
    )


def _command_startup(args) -> dict:
    """`ringmpc swarm` itself, one step of the same swarm, ``--startup-runs`` times: the run
    with the median start-up from the command's start (the fork server started early, the
    launch on numpy alone, the viewer exec'ed), its phases and the whole command's wall time
    (imports and result included), and every run's start-up."""
    runs = sorted((_one_command(args) for _ in range(args.startup_runs)),
                  key=lambda r: r["startup_from_command_s"])  # fmt: skip
    median = runs[(len(runs) - 1) // 2]
    return median | {"runs": len(runs), "startups_s": [r["startup_from_command_s"] for r in runs]}


def _one_command(args) -> dict:
    flags = [
        "--controller",
        args.controller,
        "--iterations",
        str(args.iterations),
        "--viewer",
        args.viewer,
        "--agents-per-process",
        str(args.agents_per_process),
    ]
    env = {k: v for k, v in os.environ.items() if k != PROFILE_ENV}  # its own, unprofiled
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "command"
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "ringmpc.orchestrator", "swarm", *flags, "--steps", "1",
             "--out", str(out)],
            check=True, capture_output=True, env=env, cwd=Path(__file__).resolve().parents[1],
        )  # fmt: skip
        wall = time.perf_counter() - t0
        msg = json.loads((out / "result.json").read_text())["messaging"]
    launch = msg["startup_from_command_s"] - msg["startup_s"]
    return {
        "startup_from_command_s": msg["startup_from_command_s"],
        "phases_s": {"to_launch": launch} | msg["startup_phases_s"],
        "wall_s": wall,
    }


def _heaviest(folder: Path, steps: int, top: int = 25) -> list[dict]:
    """The agents' functions with the most own time, summed over the agents' profiles: own
    and cumulative time per agent and step (us), calls per agent and step."""
    import pstats

    files = sorted(str(p) for p in folder.glob("agents-*.prof"))
    if not files:
        return []
    stats = pstats.Stats(*files)
    per = len(files) * steps
    rows = sorted(stats.stats.items(), key=lambda kv: -kv[1][2])[:top]
    return [
        {
            "function": f"{Path(file).name}:{line}:{name}",
            "own_us": 1e6 * tt / per,
            "cumulative_us": 1e6 * ct / per,
            "calls": nc / per,
        }
        for (file, line, name), (_cc, nc, tt, ct, _callers) in rows
    ]


def _cpu_per_step(kinds: dict, steps: int, in_step_ms: float, phases: dict) -> dict:
    """Where a step's CPU goes (ms a step, averaged over the run) against what the cores
    allow: a lockstep step on a saturated machine takes at least the tree's CPU over the cores."""
    cpus = os.cpu_count() or 1
    per_kind = {k: v["cpu_s"]["sum"] / steps * 1e3 for k, v in kinds.items() if v.get("cpu_s")}
    tree = sum(per_kind.values())
    decide = phases.get("agents_decide_total", {}).get("median")  # one BLAS thread: ~its CPU
    out = {
        "cpus": cpus,
        "per_kind_ms": per_kind,
        "tree_ms": tree,
        "cpu_bound_step_ms": tree / cpus,
        "step_target_budget_ms": TARGETS["step_ratio"] * in_step_ms * cpus,
    }
    if decide is not None and "agent" in per_kind:
        out["agents_decide_ms"] = decide
        out["agents_rest_ms"] = per_kind["agent"] - decide
    return out


def _children_of(pid: int) -> list[int]:
    found = []
    for entry in filter(str.isdigit, os.listdir("/proc")):
        stat = proc_stat(entry)
        if stat is not None and int(stat[1]) == pid:  # its parent
            found.append(int(entry))
    return found


def _per_process(usage: dict) -> dict:
    """One row per process: the agents an agent host runs all report its usage (one pid)."""
    out, seen = {}, set()
    for name, u in usage.items():
        pid = u.get("pid")
        if pid is None or pid not in seen:
            out[name] = u
            seen.add(pid)
    return out


def _spread(rows, key) -> dict | None:
    values = [r[key] for r in rows if r.get(key) is not None]
    if not values:
        return None
    v = np.asarray(values)
    return {"mean": float(v.mean()), "max": float(v.max()), "sum": float(v.sum())}


def _pe(out) -> float:
    from ringmpc.orchestrator.sim.results import summarize

    return summarize(out)["position_error_km"]["mean"]


if __name__ == "__main__":
    main()
