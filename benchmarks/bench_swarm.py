"""The 35-agent 400-step DMPC-IS swarm against the same run in one process (one script).

Reports both wall times and their ratio (target: swarm <= 3x in-process), the swarm's start-up
(spawn to step 0) and stepping time separately, per-step wall time, messages and bytes per
step, and CPU and peak RSS per agent process.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import emit  # noqa: E402

from orchestrator.sim.runner import run_in_process  # noqa: E402
from orchestrator.sim.scenario import Scenario  # noqa: E402
from orchestrator.swarm.supervisor import SwarmOptions, run_swarm  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--controller", default="dmpc-is")
    ap.add_argument("--steps", type=int, default=400)
    args = ap.parse_args()
    scenario = (
        Scenario().replace("controller", kind=args.controller).replace("run", steps=args.steps)
    )
    inproc = run_in_process(scenario)
    with tempfile.TemporaryDirectory() as tmp:
        result = run_swarm(scenario, Path(tmp) / "swarm", SwarmOptions(viewer="none"))
    msg = result["messaging"]
    agents = [v for k, v in msg["nodes"].items() if k.startswith("agent")]
    same = np.isclose(result["position_error_km"]["mean"], _pe(inproc), rtol=1e-9)
    emit(
        {
            "benchmark": "swarm_vs_in_process",
            "controller": args.controller,
            "satellites": len(inproc.traces.ids),
            "steps": args.steps,
            "in_process_wall_s": inproc.wall_time_s,
            "swarm_wall_s": msg["swarm_wall_time_s"],
            "ratio": msg["swarm_wall_time_s"] / inproc.wall_time_s,
            "swarm_startup_s": msg["startup_s"],
            "swarm_stepping_s": msg["stepping_s"],
            "stepping_ratio": msg["stepping_s"] / inproc.wall_time_s,
            "in_process_step_ms": inproc.wall_time_s / args.steps * 1e3,
            "swarm_step_wall_ms": msg["step_wall_ms"],
            "messages_per_step": msg["messages_per_step"],
            "bytes_per_step": msg["bytes_sent"] / args.steps,
            "deadline_misses": msg["deadline_misses"],
            "processes": msg["processes"],
            "agent_cpu_s": {"mean": _mean(agents, "cpu_s"), "max": _max(agents, "cpu_s")},
            "agent_rss_mb": {
                "mean": _mean(agents, "max_rss_mb"),
                "max": _max(agents, "max_rss_mb"),
            },
            "plant_cpu_s": msg["nodes"].get("plant-0", {}).get("cpu_s"),
            "same_result_as_in_process": bool(same),
            "target_ratio": 3.0,
        }
    )


def _pe(out) -> float:
    from orchestrator.sim.results import summarize

    return summarize(out)["position_error_km"]["mean"]


def _mean(rows, key):
    return float(np.mean([r[key] for r in rows])) if rows else None


def _max(rows, key):
    return float(np.max([r[key] for r in rows])) if rows else None


if __name__ == "__main__":
    main()
