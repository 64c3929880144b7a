"""Benchmark: the plant's cost per step with each force set (issue 17), side by side in one
run, on the paper's ring (35 survivors of 40) and on a big ring.

For each force set it builds the plant of the scenario and advances it ``--steps`` sampling
periods with the same seeded thrust (a stand-in for the controllers, so only the plant is
timed), with the compiled forces (plant/force_kernels.py) and, for the all-forces set, with
brahe called per satellite (``[plant] backend = "brahe"``). It reports the wall per step, the
right-hand-side evaluations per step and the cost per evaluation and satellite, and the ratio
to the two-body plant. Prints JSON.

    python benchmarks/bench_plant_forces.py [--steps 400] [--big 1000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import emit  # noqa: E402

from ringmpc.orchestrator.scenario import scenario_from_dict  # noqa: E402
from ringmpc.orchestrator.sim.runner import make_plant  # noqa: E402

EVERY = ["two-body", "zonal", "drag", "srp", "sun", "moon"]
SETS = {
    "two-body": ["two-body"],
    "j2": ["two-body", "j2"],
    "zonal J2..J6": ["two-body", "zonal"],
    "drag (Harris-Priester)": ["two-body", "drag"],
    "srp (conical shadow)": ["two-body", "srp"],
    "sun + moon": ["two-body", "sun", "moon"],
    "every force": EVERY,
}


def time_plants(cases: dict, steps: int, satellites: int, repeats: int) -> dict:
    """Each case's fastest of ``repeats`` timings (the machine's noise only ever adds time),
    taken in rounds of every case: this machine slows by up to 2x for minutes at a time, and
    rounds spread such a phase over every case instead of one."""
    runs: dict[str, list[dict]] = {name: [] for name in cases}
    for _ in range(repeats):
        for name, (forces, backend) in cases.items():
            runs[name].append(_time_plant(forces, steps, satellites, backend))
    return {
        name: min(rows, key=lambda row: row["ms_per_step"]) | {"repeats": repeats}
        for name, rows in runs.items()
    }


def _time_plant(forces, steps: int, satellites: int, backend: str) -> dict:
    ring = {"satellites": satellites, "deorbit": satellites // 8}
    s = scenario_from_dict({"plant": {"forces": forces, "backend": backend}, "ring": ring})
    plant = make_plant(s)
    thrust = np.random.default_rng(7).uniform(-1e-4, 1e-4, (steps, len(plant.ids), 3))
    plant.advance(thrust[0])  # first call: imports, caches
    start, evals = time.perf_counter(), plant.rhs_evaluations
    for k in range(1, steps):
        plant.advance(thrust[k])
    wall = time.perf_counter() - start
    evals = plant.rhs_evaluations - evals
    return {
        "satellites": len(plant.ids),
        "wall_s": wall,
        "ms_per_step": wall / (steps - 1) * 1e3,
        "rhs_per_step": evals / (steps - 1),
        "us_per_rhs_and_satellite": wall / evals / len(plant.ids) * 1e6,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--big", type=int, default=1000, help="satellites of the big ring")
    ap.add_argument("--brahe-steps", type=int, default=40, help="steps of the brahe backend")
    ap.add_argument("--repeats", type=int, default=3, help="timings per case; the fastest kept")
    args = ap.parse_args()
    cases = {name: (f, "compiled") for name, f in SETS.items()}
    rows = time_plants(cases, args.steps, 40, args.repeats)
    base = rows["two-body"]["ms_per_step"]
    for row in rows.values():
        row["vs_two_body"] = row["ms_per_step"] / base
    library = time_plants({"brahe": (EVERY, "brahe")}, args.brahe_steps, 40, 1)["brahe"]
    library["vs_two_body"] = library["ms_per_step"] / base
    library["vs_compiled"] = library["ms_per_step"] / rows["every force"]["ms_per_step"]
    big_steps = max(args.steps // 10, 5)
    big_cases = {name: (SETS[name], "compiled") for name in ("two-body", "every force")}
    big = time_plants(big_cases, big_steps, args.big, args.repeats)
    big["every force"]["vs_two_body"] = (
        big["every force"]["ms_per_step"] / big["two-body"]["ms_per_step"]
    )
    per_sat = {
        n: r["us_per_rhs_and_satellite"]
        for n, r in (("40", rows["every force"]), (str(args.big), big["every force"]))
    }
    emit({
        "benchmark": "plant_forces",
        "steps": args.steps,
        "paper_ring": rows,
        "every_force_with_brahe_per_satellite": library,
        "big_ring": big,
        "every_force_us_per_rhs_and_satellite": per_sat,
    })  # fmt: skip


if __name__ == "__main__":
    main()
