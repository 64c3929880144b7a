"""Study: an inclined ring under J2 told its osculating or its mean states (issue 38,
docs/FIDELITY.md, "Inclined rings").

The ring: 12 satellites at 550 km and 53 deg, satellite 3 deorbited, DMPC-IS at p = 2. Force
sets: two-body; J2; every force (J2..J6, Harris-Priester drag, SRP, Sun, Moon). Each perturbed
set is flown twice, the controllers told the osculating states (``controller.guidance =
"osculating"``, what they were told before) and the mean ones (the default there); under
every force with mean guidance once more with nothing modelled on board (``controller.
feedforward = []``: no drag or solar pressure cancelled, agents/feedforward.py). For each
run it reports the final position error of the true states and, under mean guidance, of the
mean states; the delta-v, the drag's own (what a perfect controller must spend) and the
station keeping of the run's last quarter per satellite and year. ``--shell`` adds the
shipped Walker shell (scenarios/walker-1584.toml, 1584/72/1), two-body and every force both
ways (about two minutes a run on 2 cores). Prints JSON; ``--figure PATH`` draws the error and
the cumulative delta-v against time, osculating and mean guidance side by side.

    python benchmarks/bench_inclined.py [--steps 400] [--shell] [--figure PNG]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import numpy as np  # noqa: E402
from _common import emit  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
EVERY_FORCE = ["two-body", "zonal", "drag", "srp", "sun", "moon"]
RING = {
    "orbit.altitude_m": 550e3, "orbit.inclination_deg": 53.0, "ring.satellites": 12,
    "ring.deorbit_ids": [3], "ring.deorbit": 1, "controller.kind": "dmpc-is",
    "controller.neighbors": 2,
}  # fmt: skip
RUNS = {
    "two-body": {"plant.forces": ["two-body"]},
    "J2, osculating": {"plant.forces": ["two-body", "j2"], "controller.guidance": "osculating"},
    "J2, mean": {"plant.forces": ["two-body", "j2"], "controller.guidance": "mean"},
    "every force, osculating": {"plant.forces": EVERY_FORCE, "controller.guidance": "osculating"},
    "every force, mean": {"plant.forces": EVERY_FORCE, "controller.guidance": "mean"},
    "every force, mean, nothing on board": {
        "plant.forces": EVERY_FORCE, "controller.guidance": "mean", "controller.feedforward": [],
    },
}  # fmt: skip
SHELL_RUNS = {name: f for name, f in RUNS.items() if not name.startswith("J2")}


def fly(base, fields: dict) -> dict:
    """One in-process run: its metrics, and per step its errors and cumulative delta-v."""
    from ringmpc.orchestrator.scenario import build
    from ringmpc.orchestrator.sim.results import MeanTraces, spacing_error, summarize
    from ringmpc.orchestrator.sim.runner import run_in_process

    run = build(base.with_fields(fields))
    started = time.perf_counter()
    out = run_in_process(run)
    wall_s = time.perf_counter() - started
    result, tr = summarize(out), out.traces
    shell = run.shell
    planes = shell.plane_of(tr.ids) if shell.planes > 1 else None
    radius = run.reference.radius_m
    every = max(1, tr.steps // 100)
    steps = list(range(0, tr.steps + 1, every))
    true_km = [spacing_error(tr, k, radius, planes)[0]["mean"] for k in steps]
    mean_km = None
    if tr.mean_cyl is not None:
        told = MeanTraces(tr, run)
        mean_km = [spacing_error(told, k, radius, planes)[0]["mean"] for k in steps]
    dv = (
        np.cumsum(np.linalg.norm(tr.accel_rtn_m_s2, axis=-1).sum(axis=1))
        * run.scenario.controller.dt_s
    )
    keeping = result.get("station_keeping", {})
    return {
        "guidance": result["guidance"],
        "position_error_km": result["position_error_km"],
        "mean_position_error_km": result.get("mean_elements", {}).get("position_error_km"),
        "delta_v_m_s": result["delta_v_m_s"],
        "drag_delta_v_m_s": keeping.get("drag_delta_v_m_s", 0.0),
        "station_keeping_m_s_per_sat_year": keeping.get("delta_v_m_s_per_sat_year"),
        "drag_m_s_per_sat_year": keeping.get("drag_m_s_per_sat_year"),
        "qp_fallbacks": result["qp"]["failures"],
        "wall_s": wall_s,
        "series": {
            "steps": steps,
            "true_km": true_km,
            "mean_km": mean_km,
            "delta_v_m_s": [0.0, *dv.tolist()][::every],
        },  # fmt: skip
    }


def ratios(runs: dict) -> dict:
    """The issue's targets: each perturbed run against the two-body one."""
    base = runs["two-body"]
    out = {}
    for name, r in runs.items():
        if name == "two-body":
            continue
        error = r["mean_position_error_km"] or r["position_error_km"]
        out[name] = {
            "error_vs_two_body": error["mean"] / base["position_error_km"]["mean"],
            "delta_v_vs_two_body_plus_drag": r["delta_v_m_s"]
            / (base["delta_v_m_s"] + r["drag_delta_v_m_s"]),
        }
    return out


def figure(study: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = [c for c in ("ring", "shell") if c in study]
    fig, axes = plt.subplots(len(cases), 2, figsize=(11, 4 * len(cases)), squeeze=False)
    for row, case in enumerate(cases):
        runs = study[case]["runs"]
        ax_e, ax_v = axes[row]
        for name, r in runs.items():
            s = r["series"]
            style = "-" if "mean" in name or name == "two-body" else "--"
            shown = s["mean_km"] or s["true_km"]
            ax_e.semilogy(s["steps"], np.maximum(shown, 1e-4), style, label=name)
            ax_v.plot(s["steps"], s["delta_v_m_s"], style, label=name)
        ax_e.set(xlabel="step (355 s)", ylabel="mean position error (km)",
                 title=f"{case}: error (mean states under mean guidance)")  # fmt: skip
        ax_v.set(xlabel="step (355 s)", ylabel="cumulative delta-v (m/s, whole ring)",
                 title=f"{case}: delta-v")  # fmt: skip
        for ax in (ax_e, ax_v):
            ax.grid(alpha=0.3)
        ax_v.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=400)
    p.add_argument("--shell", action="store_true", help="also the 1584-satellite Walker shell")
    p.add_argument("--figure", type=Path)
    args = p.parse_args()
    from ringmpc.orchestrator.scenario import Scenario, load_scenario

    study = {}
    ring = Scenario().with_fields(RING | {"run.steps": args.steps})
    runs = {name: fly(ring, f) for name, f in RUNS.items()}
    study["ring"] = {"scenario": RING, "runs": runs, "ratios": ratios(runs)}
    if args.shell:
        shell = load_scenario(ROOT / "scenarios" / "walker-1584.toml")
        shell = shell.with_fields({"run.steps": args.steps})
        runs = {name: fly(shell, f) for name, f in SHELL_RUNS.items()}
        study["shell"] = {"scenario": "scenarios/walker-1584.toml", "runs": runs,
                          "ratios": ratios(runs)}  # fmt: skip
    if args.figure:
        figure(study, args.figure)
    for case in study.values():
        for r in case["runs"].values():
            r.pop("series")
    emit(study)


if __name__ == "__main__":
    main()
