"""dmpc-coop against CentMPC and DMPC-IS on one scenario (the paper's by default), in process.

For each K (exchanges per step) and penalty rho, at one over-relaxation: the closed-loop mean
position error, total input and delta-v, their gaps to CentMPC's, and the wall time. With
``--link-drop P ...``: the same for each independent drop rate, beside DMPC-IS's at that rate
(CentMPC's ground links are not modelled, so its no-drop run stays the reference).
One JSON document; docs/COOPERATIVE.md quotes it.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import emit  # noqa: E402

from orchestrator.sim.results import summarize  # noqa: E402
from orchestrator.sim.runner import run_in_process  # noqa: E402
from orchestrator.sim.scenario import Scenario  # noqa: E402


def run(scenario: Scenario) -> dict:
    t0 = time.perf_counter()
    s = summarize(run_in_process(scenario))
    return {
        "position_error_km": s["position_error_km"]["mean"],
        "total_input": s["total_input"],
        "delta_v_m_s": s["delta_v_m_s"],
        "wall_s": time.perf_counter() - t0,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--iterations", type=int, nargs="+", default=[1, 3, 10, 30])
    ap.add_argument("--rho", type=float, nargs="+", default=[0.0], help="0: sqrt(w / gamma)")
    ap.add_argument("--relax", type=float, default=1.8, help="over-relaxation, in (0, 2)")
    ap.add_argument("--neighbors", type=int, default=2)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--link-drop", type=float, nargs="+", default=[0.0], help="drop rates")
    args = ap.parse_args()
    base = Scenario().replace("run", steps=args.steps)
    base = base.replace("controller", neighbors=args.neighbors)
    central = run(base.replace("controller", kind="centmpc"))
    rows, coop = {"centmpc": central}, []
    for drop in args.link_drop:
        lossy = base.replace("faults", link_drop=drop)
        rows[f"dmpc-is, drop {drop:g}"] = run(lossy.replace("controller", kind="dmpc-is"))
        for rho in args.rho:
            for k in args.iterations:
                s = lossy.replace("controller", kind="dmpc-coop", iterations=k, rho=rho)
                s = s.replace("controller", relax=args.relax)
                row = run(s) | {"iterations": k, "rho": rho, "relax": args.relax, "drop": drop}
                for name in ("position_error_km", "total_input", "delta_v_m_s"):
                    row[f"{name}_vs_centmpc"] = row[name] / central[name] - 1.0
                coop.append(row)
                print(f"drop={drop:g} K={k} rho={rho:g}: {row['position_error_km']:.3f} km",
                      file=sys.stderr)  # fmt: skip
    emit({"benchmark": "coop_vs_centmpc", "neighbors": args.neighbors, "steps": args.steps,
          "baselines": rows, "dmpc_coop": coop})  # fmt: skip


if __name__ == "__main__":
    main()
