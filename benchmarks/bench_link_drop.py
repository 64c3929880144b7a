"""Experiment: final position error and delta-v against the link-drop rate (issue 5).

FD-MPC and DMPC-IS on the paper's scenario, drop probability 0, 10, 30, 50 % per directed
link and message (seeded). FD-MPC uses no links, so its rows are a control. Prints JSON and
writes a PNG (default bench-out/link_drop.png).
"""

from __future__ import annotations

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import emit  # noqa: E402

DROPS = (0.0, 0.1, 0.3, 0.5)
CONTROLLERS = ("fd-mpc", "dmpc-is")


def one(job: tuple[str, float, int, int]) -> dict:
    from orchestrator.sim.results import summarize
    from orchestrator.sim.runner import run_in_process
    from orchestrator.sim.scenario import Scenario

    kind, drop, steps, seed = job
    scenario = (
        Scenario()
        .replace("controller", kind=kind)
        .replace("run", steps=steps)
        .replace("faults", link_drop=drop, seed=seed)
    )
    r = summarize(run_in_process(scenario))
    return {
        "controller": kind,
        "link_drop": drop,
        "position_error_km": r["position_error_km"],
        "delta_v_m_s": r["delta_v_m_s"],
        "total_input": r["total_input"],
        "faults": r["faults"]["total"],
    }


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (top, bottom) = plt.subplots(2, 1, figsize=(6, 6), sharex=True)
    for kind in CONTROLLERS:
        mine = [r for r in rows if r["controller"] == kind]
        x = [100 * r["link_drop"] for r in mine]
        top.semilogy(x, [r["position_error_km"]["mean"] for r in mine], "o-", label=kind)
        bottom.plot(x, [r["delta_v_m_s"] for r in mine], "o-", label=kind)
    top.set_ylabel("final position error, mean (km)")
    bottom.set_ylabel("delta-v, all satellites (m/s)")
    bottom.set_xlabel("link drop probability (%)")
    top.legend()
    top.grid(True, which="both", alpha=0.3)
    bottom.grid(True, alpha=0.3)
    fig.suptitle("40 satellites, 5 deorbited, p = 2, 400 steps")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--seed", type=int, default=0, help="fault seed")
    ap.add_argument("--png", type=Path, default=Path("bench-out/link_drop.png"))
    args = ap.parse_args()
    jobs = [(k, d, args.steps, args.seed) for k in CONTROLLERS for d in DROPS]
    with ProcessPoolExecutor(mp_context=get_context("spawn")) as pool:
        rows = list(pool.map(one, jobs))
    plot(rows, args.png)
    emit({"benchmark": "link_drop", "steps": args.steps, "png": str(args.png), "rows": rows})


if __name__ == "__main__":
    main()
