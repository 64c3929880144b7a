"""Local QP timing on the sequence of problems a real DMPC-IS run poses.

The problems come from a run of the paper's scenario (state and setpoint of every satellite
at every step), so the mix of box-free and saturated problems is the real one. Timed on the
same problems: the QP as the controller uses it (box-free path, else Clarabel), Clarabel
alone, and DAQP (dense active set, the independent solver) on the condensed problem.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import daqp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import emit, stats_ms  # noqa: E402

from ringmpc.agents.model import THETA  # noqa: E402
from ringmpc.agents.qp import LocalQP, ScaledModel  # noqa: E402
from ringmpc.messages.names import QpPath  # noqa: E402
from ringmpc.orchestrator.scenario import (
    Scenario,  # noqa: E402
    build,
)
from ringmpc.orchestrator.sim.runner import run_in_process  # noqa: E402


def problem_sequence(steps: int, kind: str):
    scenario = Scenario().replace("controller", kind=kind).replace("run", steps=steps)
    tr = run_in_process(scenario).traces
    x0s = tr.cyl[:steps].reshape(-1, 6)
    offsets = (tr.setpoint - tr.cyl[:steps, :, THETA]).ravel()
    return scenario, x0s, offsets


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--controller", default="dmpc-is", choices=["dmpc-is", "fd-mpc"])
    ap.add_argument("--sample", type=int, default=3000, help="problems timed with each solver")
    args = ap.parse_args()
    scenario, x0s, offsets = problem_sequence(args.steps, args.controller)
    qp = LocalQP(ScaledModel(build(scenario).params))
    pick = np.linspace(0, len(x0s) - 1, min(args.sample, len(x0s))).astype(int)
    used, clarabel_only, daqp_t, diffs, paths = [], [], [], [], []
    n = qp.nv
    sense = np.zeros(n, dtype=np.intc)
    for i in pick:
        x0, off = x0s[i], offsets[i]
        t0 = time.perf_counter()
        sol = qp.solve(x0, off)
        used.append(time.perf_counter() - t0)
        paths.append(sol.path)
        s0 = qp.model.to_scaled(x0)
        t0 = time.perf_counter()
        slow = qp.solve_clarabel(s0, off)
        clarabel_only.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        f = qp.linear_term(s0, off)
        v, _, flag, _ = daqp.solve(qp.hessian, f, np.zeros((0, n)), np.ones(n), -np.ones(n), sense)
        daqp_t.append(time.perf_counter() - t0)
        diffs.append(float(np.max(np.abs(np.asarray(v) - slow.v.ravel()))) if flag == 1 else np.inf)
    all_used = []
    for x0, off in zip(x0s, offsets, strict=True):  # the whole sequence, as the controller sees it
        t0 = time.perf_counter()
        qp.solve(x0, off)
        all_used.append(time.perf_counter() - t0)
    emit(
        {
            "benchmark": "local_qp",
            "scenario": {"controller": args.controller, "steps": args.steps, "problems": len(x0s)},
            "as_used_all_problems": stats_ms(all_used),
            "timed_sample": len(pick),
            "box_free_fraction": paths.count(QpPath.UNCONSTRAINED) / len(paths),
            "as_used": stats_ms(used),
            "clarabel_only": stats_ms(clarabel_only),
            "daqp_condensed": stats_ms(daqp_t),
            "max_abs_diff_clarabel_vs_daqp": float(np.max(diffs)),
            "target_median_ms": 0.5,
        }
    )


if __name__ == "__main__":
    main()
