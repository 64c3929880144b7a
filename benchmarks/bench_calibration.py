"""Experiment: which reading of the paper's open conventions comes closest to its Tables 2-3
(issue 18, docs/CALIBRATION.md).

Every combination of the ``[conventions]`` options (or those given) is run as a sweep on a
base scenario holding only that reading (``ringmpc sweep --scenario``), on a few scenarios and
neighbor counts (the screen); each sweep's report.json says how many of the cells it has lie
within the paper's 1 sigma and the summed |mu_ours - mu_paper| / sigma_paper. Resumable:
each candidate's sweep lives in --out/<candidate>/. Prints JSON, best first.
"""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import emit  # noqa: E402

UNITS = ("fraction", "m_s2", "newton")
COST_FROM = (0, 1)
CHIEF_PERIODS = (0.0, 16 * 355.0)  # Keplerian; 16 Ts (the paper: "64 (4 orbits)", Ts = 355 s)


def candidate_name(unit: str, cost_from: int, chief: float) -> str:
    return f"{unit}-u{cost_from}-" + ("kepler" if chief == 0.0 else f"chief{chief:g}")


def main() -> None:
    from orchestrator.experiments.report import load_rows, paper_comparison
    from orchestrator.experiments.sweep import SweepParams, run_sweep
    from orchestrator.sim.scenario import Scenario

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scenarios", type=int, default=2)
    ap.add_argument("--neighbors", default="2,4,10")
    ap.add_argument("--units", default=",".join(UNITS))
    ap.add_argument("--cost-from", default="0,1")
    ap.add_argument("--chief-periods", default=",".join(f"{c:g}" for c in CHIEF_PERIODS))
    ap.add_argument("--out", type=Path, default=Path("bench-out/calibration"))
    ap.add_argument("--jobs", type=int, default=None)
    args = ap.parse_args()
    grid = itertools.product(
        args.units.split(","),
        [int(x) for x in args.cost_from.split(",")],
        [float(x) for x in args.chief_periods.split(",")],
    )
    rows = []
    for unit, cost_from, chief in grid:
        name = candidate_name(unit, cost_from, chief)
        base = Scenario().replace(
            "conventions",
            input_weight_unit=unit, input_cost_from_step=cost_from, chief_period_s=chief,
        )  # fmt: skip
        params = SweepParams(
            scenarios=args.scenarios,
            neighbors=tuple(int(p) for p in args.neighbors.split(",")),
            base=base.to_dict(),
        )
        print(f"calibration: {name}", file=sys.stderr, flush=True)
        run_sweep(params, args.out / name, args.jobs)
        found = paper_comparison(load_rows(args.out / name))
        rows.append({
            "candidate": name,
            "conventions": {"input_weight_unit": unit, "input_cost_from_step": cost_from,
                            "chief_period_s": chief},
            "cells_compared": found["compared"],
            "within_1_sigma": found["within_1_sigma"],
            "normalized_error_sum": found["normalized_error_sum"],
            "cells": [
                {k: c[k] for k in ("table", "neighbors", "controller", "within_1_sigma")}
                | {"ours_mu": c["ours"]["mu"], "paper_mu": c["paper"]["mu"]}
                for c in found["cells"] if c["ours"] is not None
            ],
        })  # fmt: skip
    rows.sort(key=lambda r: (-r["within_1_sigma"], r["normalized_error_sum"]))
    emit({"benchmark": "calibration", "scenarios": args.scenarios, "candidates": rows})


if __name__ == "__main__":
    main()
