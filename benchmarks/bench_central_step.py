"""CentMPC step time on the paper's scenario: the joint QP of 35 satellites each step."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import emit, stats_ms  # noqa: E402

from ringmpc.agents.central import CentralController  # noqa: E402
from ringmpc.orchestrator.scenario import (
    Scenario,  # noqa: E402
    build,
)
from ringmpc.orchestrator.sim.runner import run_in_process  # noqa: E402
from ringmpc.plant.record import PATH_CODES  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=400)
    args = ap.parse_args()
    scenario = Scenario().replace("controller", kind="centmpc").replace("run", steps=args.steps)
    out = run_in_process(scenario)
    tr = out.traces
    clarabel_steps = tr.qp_path[:, 0] == PATH_CODES["clarabel"]
    # The joint Clarabel solve alone, forced on the first step's states (first call builds it).
    ctrl = CentralController(build(scenario).params, scenario.controller.neighbors)
    states = {sat: tr.cyl[0, col] for col, sat in enumerate(tr.ids)}
    t0 = time.perf_counter()
    ctrl.decide_all(states)
    first = time.perf_counter() - t0
    again = []
    for _ in range(5):
        t0 = time.perf_counter()
        ctrl.decide_all(states)
        again.append(time.perf_counter() - t0)
    emit(
        {
            "benchmark": "centmpc_step",
            "satellites": len(tr.ids),
            "steps": args.steps,
            "per_step": stats_ms(tr.step_solve_s),
            "steps_needing_clarabel": int(np.sum(clarabel_steps)),
            "per_step_clarabel": stats_ms(tr.step_solve_s[clarabel_steps])
            if clarabel_steps.any()
            else None,
            "per_step_box_free": stats_ms(tr.step_solve_s[~clarabel_steps]),
            "first_step_including_build_ms": first * 1e3,
            "first_step_repeated": stats_ms(again),
            "optimization_time_s": float(np.sum(tr.step_solve_s)),
            "target_ms_per_step": 50.0,
        }
    )


if __name__ == "__main__":
    main()
