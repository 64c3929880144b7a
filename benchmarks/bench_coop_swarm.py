"""Issue 15's swarm target, side by side: the dmpc-coop swarm's step against DMPC-IS's.

With ``--tolerance`` (and ``--coop-drift``) dmpc-coop ends a step's exchanges once the
residuals are within it, so the steps' mean is reported beside the median.

Runs the paper's scenario as a swarm (one process per spacecraft, the default) with each
controller in turn, ``--pairs`` times, the order swapped from pair to pair so that a drift in
the machine's speed does not favour one. Per run: the step wall median and p95, messages
published and delivered per step, and the agents' CPU per agent and step (start-up
included: about 0.1 s an agent, a few per cent of a 400-step run's); per pair the
ratio of the step medians, and their median over the pairs, against the target (at most 3x
with K = 10). One JSON document; docs/COOPERATIVE.md quotes it.

    python benchmarks/bench_coop_swarm.py --pairs 3 --steps 100
    python benchmarks/bench_coop_swarm.py --iterations 30 --tolerance 1e-5 --min-iterations 6 \
        --coop-rho 2098.3   # the best setting found (docs/COOPERATIVE.md)
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import emit  # noqa: E402

from ringmpc.orchestrator.scenario import Scenario  # noqa: E402
from ringmpc.orchestrator.swarm.supervisor import SwarmOptions, run_swarm  # noqa: E402

TARGET_RATIO = 3.0  # issue 15: a K = 10 step at most 3x the DMPC-IS swarm's
CONTROLLERS = ("dmpc-coop", "dmpc-is")


def one_swarm(scenario: Scenario, viewer: str, agents_per_process: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        options = SwarmOptions(viewer=viewer, agents_per_process=agents_per_process)
        result = run_swarm(scenario, Path(tmp) / "swarm", options)
    msg, steps = result["messaging"], scenario.run.steps
    agents = [u for name, u in msg["nodes"].items() if name.startswith("agent-")]
    received = sum(u.get("messages_received", 0) for u in msg["nodes"].values())
    return {
        "complete": bool(result["complete"]),
        "step_wall_ms": msg["step_wall_ms"]
        | {"mean": 1e3 * msg["stepping_s"] / max(msg["steps_completed"], 1)},
        "messages_per_step": msg["messages_per_step"],
        "deliveries_per_step": received / steps,
        "agent_cpu_ms_per_step": 1e3 * statistics.mean(u["cpu_s"] for u in agents) / steps,
        "deadline_misses": msg["deadline_misses"],
        "position_error_km": result["position_error_km"]["mean"],
    } | _rounds(agents)


def _rounds(agents: list[dict]) -> dict:
    """dmpc-coop: exchanges per step, the median over the agents of each one's median."""
    per_agent = [u["rounds_per_step"] for u in agents if "rounds_per_step" in u]
    if not per_agent:
        return {}
    return {
        "rounds_per_step": {
            "median": statistics.median(r["median"] for r in per_agent),
            "max": max(r["max"] for r in per_agent),
        }
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--pairs", type=int, default=3)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--iterations", type=int, default=10, help="dmpc-coop: exchanges per step")
    ap.add_argument("--coop-drift", type=float, default=0.0, help="dmpc-coop: the prediction")
    ap.add_argument(
        "--tolerance", type=float, default=0.0, help="dmpc-coop: residual that ends a step early"
    )
    ap.add_argument("--coop-rho", type=float, default=0.0, help="dmpc-coop: the penalty (0: auto)")
    ap.add_argument(
        "--min-iterations",
        type=int,
        default=0,
        help="dmpc-coop: exchanges before the tolerance may end a step",
    )
    ap.add_argument("--viewer", default="none", help="none | save")
    ap.add_argument("--agents-per-process", type=int, default=1)
    args = ap.parse_args()
    base = Scenario().replace("run", steps=args.steps)
    scenarios = {
        "dmpc-coop": base.replace(
            "controller",
            kind="dmpc-coop",
            iterations=args.iterations,
            coop_drift=args.coop_drift,
            tolerance=args.tolerance,
            rho=args.coop_rho,
            min_iterations=args.min_iterations,
        ),
        "dmpc-is": base.replace("controller", kind="dmpc-is"),
    }
    pairs = []
    for i in range(args.pairs):
        order = CONTROLLERS if i % 2 == 0 else CONTROLLERS[::-1]
        runs = {}
        for kind in order:
            print(f"pair {i + 1}/{args.pairs}: {kind}", file=sys.stderr, flush=True)
            runs[kind] = one_swarm(scenarios[kind], args.viewer, args.agents_per_process)
        step = {k: r["step_wall_ms"] for k, r in runs.items()}
        ratio = step["dmpc-coop"]["median"] / step["dmpc-is"]["median"]
        mean_ratio = step["dmpc-coop"]["mean"] / step["dmpc-is"]["mean"]
        pairs.append({"first": order[0], "runs": runs, "ratio": ratio, "mean_ratio": mean_ratio})
    ratios = [p["ratio"] for p in pairs]
    mean_ratios = [p["mean_ratio"] for p in pairs]
    emit(
        {
            "benchmark": "coop_swarm_vs_dmpc_is_swarm",
            "iterations": args.iterations,
            "coop_drift": args.coop_drift,
            "tolerance": args.tolerance,
            "coop_rho": args.coop_rho,
            "min_iterations": args.min_iterations,
            "steps": args.steps,
            "viewer": args.viewer,
            "agents_per_process": args.agents_per_process,
            "pairs": pairs,
            "step_ratio": {"median": statistics.median(ratios), "min": min(ratios),
                           "max": max(ratios)},
            # the steps' mean: a tolerance that ends most steps early leaves a long tail
            "mean_step_ratio": {"median": statistics.median(mean_ratios),
                                "min": min(mean_ratios), "max": max(mean_ratios)},
            "target_ratio": TARGET_RATIO,
            "met": statistics.median(ratios) <= TARGET_RATIO,
        }
    )  # fmt: skip


if __name__ == "__main__":
    main()
