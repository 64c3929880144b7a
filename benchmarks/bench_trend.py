"""Experiment: how well a late plan's terminal angle is predicted, per lateness (issue 16).

Runs one scenario of the link study (scenario ``--seed`` j, p = 2, the study's deorbits) in
process under loss, once per closed loop asked for (``--loops``: trend baselines, each with
``stale_plans = extrapolate``, ``--limit`` and age 30), and records every satellite's planned
terminal angle at every step through the runner's observer. From those and the seeded link
model it rebuilds what each satellite knew of each neighbor at each step (the newest plan
received, m steps late) and scores each predictor of the plan the neighbor actually made at
k - 1 against it: hold (the paper), and the trend over at least B steps for each B of
``--baselines`` (with and without the limit). Scored from ``--from-step`` on, by the median
absolute error (urad) per lateness m. It also gives the loop's median step-to-step change of
the terminal angles: how calm the neighbors are that the predictors have to follow. Prints
JSON.

    .venv/bin/python benchmarks/bench_trend.py --seed 1 --drop 0.5 --loops 2,16
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import emit  # noqa: E402

from ringmpc.orchestrator.scenario import build

LATENESS = (1, 2, 4, 8, 12, 16, 24)
MAX_PLAN_AGE = 30


def study_scenario(j: int, drop: float, model: str, limit: int, trend_steps: int):
    from ringmpc.orchestrator.experiments.links import LinkRunSpec, LinkStudyParams
    from ringmpc.orchestrator.experiments.sweep import deorbited_for

    p = LinkStudyParams(variants=("dmpc-is",))
    spec = LinkRunSpec(j, p.seed + j, "dmpc-is", model, drop, p, deorbited_for(p, j))
    return (
        spec.scenario()
        .replace(
            "controller", stale_plans="extrapolate", extrapolate_steps=limit,
            trend_steps=trend_steps,
        )
        .replace("faults", max_plan_age=MAX_PLAN_AGE)
    )  # fmt: skip


def fly(scenario) -> tuple[dict, dict, float]:
    """({(sat, k): planned terminal angle}, {(sat, k): chosen neighbor ids}, final error)."""
    from ringmpc.agents.model import THETA
    from ringmpc.orchestrator.sim.results import summarize
    from ringmpc.orchestrator.sim.runner import run_in_process

    terminal, chosen = {}, {}

    def observe(k, traces, decided):
        for sat, d in decided.items():
            terminal[(sat, k)] = float(d.plan[-1, THETA])
            chosen[(sat, k)] = d.neighbors.ids

    out = run_in_process(scenario, observe=observe)
    return terminal, chosen, summarize(out)["position_error_km"]["mean"]


def score(scenario, terminal, chosen, baselines, limit, from_step) -> dict:
    from ringmpc.agents.neighbors import wrap_angle

    faults = build(scenario).links
    steps = 1 + max(k for _, k in terminal)
    errors = defaultdict(lambda: defaultdict(list))  # predictor -> m -> |error| (rad)
    for (i, k), ids in chosen.items():
        if k < from_step:
            continue
        for j in ids:
            # what i received of j: plans j made for i (i among its chosen) the links let by
            got = [
                s for s in range(max(0, k - 1 - MAX_PLAN_AGE - max(baselines) - 2), k)
                if (j, s) in terminal and i in chosen[(j, s)] and not faults.dropped(j, i, s)
            ]  # fmt: skip
            if not got or (j, k - 1) not in terminal:
                continue
            s = max(got)
            m = k - 1 - s
            if m == 0 or m > MAX_PLAN_AGE:
                continue
            truth, last = terminal[(j, k - 1)], terminal[(j, s)]
            errors["hold"][m].append(abs(float(wrap_angle(last - truth))))
            for b in baselines:
                earlier = [x for x in got if x <= s - b]
                trend = 0.0
                if earlier:
                    base = max(earlier)
                    trend = float(wrap_angle(last - terminal[(j, base)])) / (s - base)
                for name, moved in ((f"trend{b}", m), (f"trend{b}+limit", min(m, limit))):
                    guess = last + trend * moved
                    errors[name][m].append(abs(float(wrap_angle(guess - truth))))
    calm = [
        abs(float(wrap_angle(terminal[(sat, k)] - terminal[(sat, k - 1)])))
        for (sat, k) in terminal
        if k >= from_step and (sat, k - 1) in terminal
    ]
    return {
        "median_abs_error_urad": {
            name: {
                str(m): float(np.median(by_m[m]) * 1e6) if by_m.get(m) else None for m in LATENESS
            }
            for name, by_m in errors.items()
        },
        "late_uses": sum(len(v) for v in errors["hold"].values()),
        "median_terminal_change_urad_per_step": float(np.median(calm) * 1e6),
        "steps": steps,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=1, help="scenario j of the link study")
    ap.add_argument("--drop", type=float, default=0.5)
    ap.add_argument("--model", default="gilbert-elliott", help="independent or gilbert-elliott")
    ap.add_argument("--limit", type=int, default=10, help="extrapolate_steps of every loop")
    ap.add_argument("--loops", default="2,16", help="the loops' trend_steps, comma-separated")
    ap.add_argument("--baselines", default="2,16", help="predictors' trend baselines scored")
    ap.add_argument("--from-step", type=int, default=100)
    args = ap.parse_args()
    baselines = [int(x) for x in args.baselines.split(",")]
    loops = []
    for b in (int(x) for x in args.loops.split(",")):
        scenario = study_scenario(args.seed, args.drop, args.model, args.limit, b)
        terminal, chosen, final_km = fly(scenario)
        row = score(scenario, terminal, chosen, baselines, args.limit, args.from_step)
        loops.append({"trend_steps": b, "final_error_km": final_km, **row})
        print(f"loop trend_steps={b}: {final_km:.3f} km", file=sys.stderr, flush=True)
    emit({
        "benchmark": "trend", "scenario": args.seed, "drop": args.drop, "model": args.model,
        "extrapolate_steps": args.limit, "max_plan_age": MAX_PLAN_AGE,
        "from_step": args.from_step, "loops": loops,
    })  # fmt: skip


if __name__ == "__main__":
    main()
