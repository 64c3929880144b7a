"""Experiment: which reading of the paper's open conventions comes closest to its Tables 2-3
(issue 18, docs/CALIBRATION.md).

Every combination of the ``[conventions]`` options (or those given) is run as a sweep on a
base scenario holding only that reading (``ringmpc sweep --scenario``), on a few scenarios and
neighbor counts (the screen); each sweep's report.json says how many of the cells it has lie
within the paper's 1 sigma and the summed |mu_ours - mu_paper| / sigma_paper. Resumable:
each candidate's sweep lives in --out/<candidate>/. Prints JSON, best first.

``--figure PNG`` also draws every candidate's cells beside the paper's mu and sigma (Tables 2
and 3 against p, one panel per table and controller); ``--plot-only`` draws the candidates
already under --out without running anything.

    python benchmarks/bench_calibration.py --scenarios 10 --neighbors 2,4,6,8,10 \
        --units newton --cost-from 0 --chief-periods 0 --out bench-out/confirm
    python benchmarks/bench_calibration.py --out bench-out/confirm --plot-only \
        --figure docs/figures/calibration.png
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
    from ringmpc.orchestrator.experiments.report import load_rows, paper_comparison
    from ringmpc.orchestrator.experiments.sweep import SweepParams, run_sweep
    from ringmpc.orchestrator.scenario import Scenario

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scenarios", type=int, default=2)
    ap.add_argument("--neighbors", default="2,4,10")
    ap.add_argument("--units", default=",".join(UNITS))
    ap.add_argument("--cost-from", default="0,1")
    ap.add_argument("--chief-periods", default=",".join(f"{c:g}" for c in CHIEF_PERIODS))
    ap.add_argument("--out", type=Path, default=Path("bench-out/calibration"))
    ap.add_argument("--jobs", type=int, default=None)
    ap.add_argument("--figure", type=Path, default=None, help="draw the candidates' cells")
    ap.add_argument("--plot-only", action="store_true", help="run nothing; draw --out's")
    args = ap.parse_args()
    if args.plot_only:
        if args.figure is None:
            ap.error("--plot-only: give --figure PNG")
        done = sorted(d for d in args.out.iterdir() if (d / "sweep.json").exists())
        draw(done, args.figure)
        return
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
    if args.figure is not None:
        draw([args.out / r["candidate"] for r in rows], args.figure)


CONTROLLERS = ("centmpc", "fd-mpc", "dmpc-is")
TITLES = {2: "Table 2: position error [km]", 3: "Table 3: total input [m/s^2]"}


def draw(candidate_dirs: list[Path], path: Path) -> None:
    """Two rows (Tables 2, 3) by three controllers: the paper's mu +- sigma against p, and
    each candidate's mu +- sigma over its scenarios, labelled with its cells within 1 sigma."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ringmpc.orchestrator.experiments.report import load_rows, paper_comparison

    fig, axes = plt.subplots(2, 3, figsize=(13, 7), sharex=True)
    found = {d.name: paper_comparison(load_rows(d)) for d in candidate_dirs}
    for row, table in enumerate((2, 3)):
        for col, controller in enumerate(CONTROLLERS):
            ax = axes[row, col]
            paper = [c for c in next(iter(found.values()))["cells"]
                     if c["table"] == table and c["controller"] == controller]  # fmt: skip
            p = [c["neighbors"] for c in paper]
            ax.errorbar(p, [c["paper"]["mu"] for c in paper],
                        yerr=[c["paper"]["sigma"] for c in paper], color="black", lw=2.5,
                        capsize=4, label="paper", zorder=3)  # fmt: skip
            for k, (name, result) in enumerate(found.items()):
                cells = [c for c in result["cells"] if c["ours"] is not None
                         and c["table"] == table and c["controller"] == controller]  # fmt: skip
                if not cells:
                    continue
                ax.errorbar([c["neighbors"] + 0.15 * (k + 1) for c in cells],
                            [c["ours"]["mu"] for c in cells],
                            yerr=[c["ours"]["sigma"] or 0.0 for c in cells], marker="o", ms=4,
                            capsize=2, label=f"{name} ({result['within_1_sigma']}/"
                            f"{result['compared']})")  # fmt: skip
            ax.set_yscale("log")
            ax.set_title(f"{TITLES[table]}, {controller}", fontsize=9)
            ax.grid(True, which="both", alpha=0.3)
            if row == 1:
                ax.set_xlabel("neighbors p")
    axes[0, 0].legend(fontsize=7, title="reading (cells within the paper's 1 sigma)",
                      title_fontsize=7)  # fmt: skip
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    print(f"calibration: wrote {path}", file=sys.stderr)


if __name__ == "__main__":
    main()
