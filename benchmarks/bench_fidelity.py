"""Study: the three controllers under the high-fidelity plant (issue 17, docs/FIDELITY.md).
The controllers keep their HCW model; only the plant changes.

Two scenarios: "reconfiguration", the paper's (35 of 40 re-space); "station keeping", the
full ring of 40 already equally spaced, where every input answers a disturbance. There the
delta-v per satellite and year is set beside the drag's own: the mean |a_drag| over the
run's truth, per year (what holding the ring against drag must cost at least).

Force sets: two-body; + J2; + J2..J6 and Harris-Priester drag; the same with a 20 % spread of
the satellites' drag areas (differential drag); every force (zonal, drag with spread, SRP
with the conical shadow, Sun, Moon). For each (set, controller) one in-process run of the
scenario; it reports the final position error, the total input, the delta-v and its rate per
year of station keeping, the QP fallbacks and the plant's right-hand-side evaluations.
Prints JSON; ``--figure PATH`` also draws the figure.

    python benchmarks/bench_fidelity.py [--steps 400] [--workers 2] [--figure PNG]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import numpy as np  # noqa: E402
from _common import emit  # noqa: E402

CONTROLLERS = ("centmpc", "fd-mpc", "dmpc-is")
YEAR_S = 365.25 * 86400.0
SETS = {
    "two-body": {"forces": ["two-body"]},
    "+J2": {"forces": ["two-body", "j2"]},
    "+J2..J6, drag": {"forces": ["two-body", "zonal", "drag"]},
    "+drag spread 20 %": {"forces": ["two-body", "zonal", "drag"], "ballistic_spread": 0.2},
    "every force": {
        "forces": ["two-body", "zonal", "drag", "srp", "sun", "moon"],
        "ballistic_spread": 0.2,
    },
    "every force, SS model": {
        "forces": ["two-body", "zonal", "drag", "srp", "sun", "moon"],
        "ballistic_spread": 0.2,
        "model": "schweighart-sedwick",  # the controllers' model, not the plant's
    },
}


SCENARIOS = {"reconfiguration": {}, "station keeping": {"deorbit": 0}}


def drag_delta_v_per_year(scenario, run) -> float:
    """Mean |a_drag| over every 10th step's truth and all satellites, times a year (m/s)."""
    from ringmpc.orchestrator.scenario import build
    from ringmpc.plant.forces import Perturbations

    model = dataclasses.replace(build(scenario).forces, forces=("drag",))
    drag = Perturbations(model, build(scenario).craft, scenario.orbit.mu_m3_s2)
    dt_s = scenario.controller.dt_s
    norms = [
        np.linalg.norm(drag.accel(k * dt_s, x[:, :3], x[:, 3:]), axis=1)
        for k, x in enumerate(run.traces.eci_m)
        if k % 10 == 0
    ]
    return float(np.mean(norms) * YEAR_S)


def one_run(job: tuple[str, str, str, int]) -> dict:
    from ringmpc.orchestrator.scenario import scenario_from_dict
    from ringmpc.orchestrator.sim.results import summarize
    from ringmpc.orchestrator.sim.runner import run_in_process

    case, name, kind, steps = job
    plant = dict(SETS[name])
    controller = {"kind": kind, "model": plant.pop("model", "hcw")}
    scenario = scenario_from_dict(
        {"plant": plant, "controller": controller, "run": {"steps": steps},
         "ring": SCENARIOS[case]}
    )  # fmt: skip
    start = time.perf_counter()
    run = run_in_process(scenario)
    summary = summarize(run)
    duration_s = steps * scenario.controller.dt_s
    satellites = len(scenario.survivor_ids())  # the per-year figures are per satellite
    drag = "drag" in SETS[name]["forces"]
    return {
        "scenario": case,
        "forces": name,
        "controller": kind,
        "drag_delta_v_per_year_m_s": drag_delta_v_per_year(scenario, run) if drag else 0.0,
        "position_error_km": summary["position_error_km"]["mean"],
        "total_input_m_s2": summary["total_input"],
        "delta_v_m_s": summary["delta_v_m_s"],
        "delta_v_per_year_m_s": summary["delta_v_m_s"] / duration_s * YEAR_S / satellites,
        "qp_fallbacks": summary["qp"]["paths"]["fallback"],
        "plant_rhs_evaluations": summary["plant_rhs_evaluations"],
        "wall_s": time.perf_counter() - start,
    }


def draw(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(SETS)
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5))
    width = 0.8 / len(CONTROLLERS)
    panels = (("position_error_km", "final mean position error (km)"),
              ("delta_v_per_year_m_s", "delta-v per satellite and year (m/s)"))  # fmt: skip
    for row_axes, case in zip(axes, SCENARIOS, strict=True):
        for ax, (key, label) in zip(row_axes, panels, strict=True):
            for j, kind in enumerate(CONTROLLERS):
                got = {
                    r["forces"]: r for r in rows if (r["controller"], r["scenario"]) == (kind, case)
                }
                x = [i + (j - 1) * width for i in range(len(names))]
                ax.bar(x, [max(got[n][key], 1e-6) for n in names], width, label=kind)
            if key == "delta_v_per_year_m_s" and case == "station keeping":
                own = {r["forces"]: r["drag_delta_v_per_year_m_s"] for r in rows
                       if r["scenario"] == case}  # fmt: skip
                drag = [own[n] for n in names]
                ax.plot(range(len(names)), [d if d else np.nan for d in drag], "k_",
                        markersize=22, label="the drag's own")  # fmt: skip
            ax.set_xticks(range(len(names)), names, rotation=20, ha="right", fontsize=8)
            ax.set_yscale("log")
            ax.set_ylabel(label, fontsize=9)
            ax.set_title(case, fontsize=10)
            ax.grid(axis="y", alpha=0.3)
            ax.legend(fontsize=7)
    fig.suptitle("p = 2, 400 steps of 355 s, under the high-fidelity plant")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--figure", type=Path, default=None)
    args = ap.parse_args()
    jobs = [(c, n, k, args.steps) for c in SCENARIOS for n in SETS for k in CONTROLLERS]
    with ProcessPoolExecutor(args.workers, mp_context=get_context("spawn")) as pool:
        rows = []
        for row in pool.map(one_run, jobs):
            rows.append(row)
            done = f"{row['scenario']}, {row['forces']}, {row['controller']}"
            print(f"{len(rows)}/{len(jobs)} {done}", file=sys.stderr)
    if args.figure is not None:
        draw(rows, args.figure)
    emit({"benchmark": "fidelity", "steps": args.steps, "runs": rows})


if __name__ == "__main__":
    main()
