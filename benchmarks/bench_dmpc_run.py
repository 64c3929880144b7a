"""A whole DMPC-IS run of the paper's scenario (40 satellites, 5 deorbited -> 35, 400 steps)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import emit, stats_ms  # noqa: E402

from ringmpc.orchestrator.scenario import Scenario  # noqa: E402
from ringmpc.orchestrator.sim.results import summarize  # noqa: E402
from ringmpc.orchestrator.sim.runner import run_in_process  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--controller", default="dmpc-is")
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    scenario = (
        Scenario().replace("controller", kind=args.controller).replace("run", steps=args.steps)
    )
    walls, last = [], None
    for _ in range(args.repeat):
        last = run_in_process(scenario)
        walls.append(last.wall_time_s)
    result = summarize(last)
    opt = float(np.sum(last.traces.step_solve_s))
    emit(
        {
            "benchmark": "whole_run",
            "controller": args.controller,
            "satellites": len(last.traces.ids),
            "steps": args.steps,
            "wall_time_s": walls,
            "controller_time_s": opt,
            "plant_and_overhead_s": last.wall_time_s - opt,
            "plant_rhs_evaluations_per_step": last.rhs_evaluations / args.steps,
            "per_step_controller": stats_ms(last.traces.step_solve_s),
            "position_error_km": result["position_error_km"],
            "qp": result["qp"],
            "target_wall_time_s": 10.0,
        }
    )


if __name__ == "__main__":
    main()
