"""dmpc-coop against CentMPC and DMPC-IS on one scenario (the paper's by default), in process.

``--seed J`` draws the deorbited satellites from seed J instead: scenario j of ``ringmpc
sweep`` (its default seed 0) is ``--seed j``.

For each K (exchanges per step) and penalty rho, at one over-relaxation: the closed-loop mean
position error, total input and delta-v, their gaps to CentMPC's, and the wall time. With
``--link-drop P ...``: the same for each independent drop rate, beside DMPC-IS's at that rate
(CentMPC's ground links are not modelled, so its no-drop run stays the reference).

Per step, every ``--gap-every`` steps of each dmpc-coop run: the joint problem's objective
(paper eq. optProblemRingCent, scaled) at the agents' inputs against its optimum on the same
states (CentMPC's joint QP), as the relative suboptimality (J - J*) / (J(0) - J*), where J(0)
is the objective with no thrust. Its median and max over the sampled steps.
One JSON document; docs/COOPERATIVE.md quotes it.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import emit  # noqa: E402

from ringmpc.agents.central import CentralController  # noqa: E402
from ringmpc.orchestrator.scenario import (
    Scenario,  # noqa: E402
    build,
)
from ringmpc.orchestrator.sim.results import summarize  # noqa: E402
from ringmpc.orchestrator.sim.runner import run_in_process  # noqa: E402


def run(scenario: Scenario, gap_every: int = 0) -> dict:
    gaps = ObjectiveGap(scenario, gap_every) if gap_every else None
    t0 = time.perf_counter()
    s = summarize(run_in_process(scenario, observe=gaps))
    out = {
        "position_error_km": s["position_error_km"]["mean"],
        "total_input": s["total_input"],
        "delta_v_m_s": s["delta_v_m_s"],
        "wall_s": time.perf_counter() - t0,
    }
    return out | (gaps.summary() if gaps else {})


class ObjectiveGap:
    """The joint objective at the agents' inputs against CentMPC's optimum, sampled."""

    def __init__(self, scenario: Scenario, every: int):
        self.every, self.gaps = every, []
        self.central = CentralController(build(scenario).params, scenario.controller.neighbors)
        self.m = self.central.model

    def __call__(self, k: int, traces, decided) -> None:
        if k % self.every or not decided:
            return
        ids = sorted(decided)
        states = {i: traces.cyl[k][traces.ids.index(i)] for i in ids}
        best = self.central.decide_all(states)
        v_got = np.array([decided[i].qp.v.ravel() for i in ids])
        v_best = np.array([best[i].qp.v.ravel() for i in ids])
        objective = self.objective_at(ids, np.array([states[i] for i in ids]))
        j_got, j_best, j_zero = (objective(v) for v in (v_got, v_best, np.zeros_like(v_got)))
        self.gaps.append((j_got - j_best) / (j_zero - j_best))

    def objective_at(self, ids, x0s):
        """The joint objective on these states, as a function of every satellite's inputs:
        each one's own cost (up to its constant) plus w ||D t - c||^2, scaled."""
        m, w = self.m, self.m.w_theta
        s0 = m.to_scaled_many(x0s)
        _, d, c = self.central.graph(ids, x0s[:, 1])
        q = s0 @ m.q0_x.T  # each satellite's linear term
        t_free = s0 @ m.phi_theta_end

        def objective(v) -> float:
            own = 0.5 * np.einsum("ij,jk,ik->", v, m.h0, v) + np.sum(q * v)
            t = v @ m.g_theta + t_free
            return float(own + w * np.sum((d @ t - c) ** 2))

        return objective

    def summary(self) -> dict:
        g = np.asarray(self.gaps)
        summary = {"median": float(np.median(g)), "max": float(g.max()), "steps": int(g.size)}
        return {"objective_gap": summary | {"every": self.every}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--iterations", type=int, nargs="+", default=[1, 3, 10, 30])
    ap.add_argument("--rho", type=float, nargs="+", default=[0.0], help="0: sqrt(w / gamma)")
    ap.add_argument("--relax", type=float, default=1.8, help="over-relaxation, in (0, 2)")
    ap.add_argument("--drift", type=float, nargs="+", default=[0.0],
                    help="the warm start's share of the predicted drift (0: off)")  # fmt: skip
    ap.add_argument("--drift-filter", type=float, default=0.1, help="that prediction's filter")
    ap.add_argument("--tolerance", type=float, default=0.0,
                    help="rad: residual that ends a step's exchanges early (0: off)")  # fmt: skip
    ap.add_argument("--seed", type=int, default=None, help="draw the deorbited set from it")
    ap.add_argument("--neighbors", type=int, default=2)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--link-drop", type=float, nargs="+", default=[0.0], help="drop rates")
    ap.add_argument("--gap-every", type=int, default=10, help="objective gap: sample; 0: off")
    ap.add_argument("--figure", metavar="PNG", help="draw the gaps against K into PNG")
    ap.add_argument("--plot-only", metavar="JSON", help="draw --figure from an earlier output")
    args = ap.parse_args()
    if args.plot_only:
        plot(json.loads(Path(args.plot_only).read_text()), args.figure or "coop.png")
        return
    base = Scenario().replace("run", steps=args.steps)
    if args.seed is not None:
        base = base.replace("ring", seed=args.seed)
    base = base.replace("controller", neighbors=args.neighbors)
    central = run(base.replace("controller", kind="centmpc"))
    rows, coop = {"centmpc": central}, []
    for drop in args.link_drop:
        lossy = base.replace("faults", link_drop=drop)
        rows[f"dmpc-is, drop {drop:g}"] = run(lossy.replace("controller", kind="dmpc-is"))
        for rho, drift, k in itertools.product(args.rho, args.drift, args.iterations):
            s = lossy.replace("controller", kind="dmpc-coop", iterations=k, rho=rho)
            s = s.replace("controller", relax=args.relax, coop_drift=drift,
                          coop_drift_filter=args.drift_filter)  # fmt: skip
            s = s.replace("controller", tolerance=args.tolerance)
            row = run(s, args.gap_every)
            row |= {"iterations": k, "rho": rho, "relax": args.relax, "drop": drop,
                    "drift": drift, "drift_filter": args.drift_filter,
                    "tolerance": args.tolerance}  # fmt: skip
            for name in ("position_error_km", "total_input", "delta_v_m_s"):
                row[f"{name}_vs_centmpc"] = row[name] / central[name] - 1.0
            coop.append(row)
            print(f"drop={drop:g} K={k} rho={rho:g} drift={drift:g}: "
                  f"{row['position_error_km']:.3f} km",
                  file=sys.stderr)  # fmt: skip
    out = {"benchmark": "coop_vs_centmpc", "neighbors": args.neighbors, "steps": args.steps,
           "seed": base.ring.seed, "deorbited": base.deorbited_ids(),
           "baselines": rows, "dmpc_coop": coop}  # fmt: skip
    emit(out)
    if args.figure:
        plot(out, args.figure)


def plot(result: dict, path: str) -> None:
    """The gaps to CentMPC against K, one line per drop rate (and drift share, when several
    were run): the final position error's, the total input's (left, percent) and the
    per-step objective gap's median (right, log)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 4), layout="constrained")
    left, right = fig.subplots(1, 2)
    rows = result["dmpc_coop"]
    central = result["baselines"]["centmpc"]
    drifts = sorted({r.get("drift", 0.0) for r in rows})
    lines = sorted({(r["drop"], r.get("drift", 0.0)) for r in rows})
    for n, (drop, drift) in enumerate(lines):
        mine = sorted((r for r in rows if (r["drop"], r.get("drift", 0.0)) == (drop, drift)),
                      key=lambda r: r["iterations"])  # fmt: skip
        ks = [r["iterations"] for r in mine]
        color = f"C{n}"
        name = f"{drop:g}, drift {drift:g}" if len(drifts) > 1 else f"{drop:g}"
        err = [100 * r["position_error_km_vs_centmpc"] for r in mine]
        inp = [100 * r["total_input_vs_centmpc"] for r in mine]
        left.plot(ks, err, "o-", color=color, label=f"position error, drop {name}")
        left.plot(ks, inp, "s--", color=color, label=f"total input, drop {name}")
        if all("objective_gap" in r for r in mine):
            gap = [r["objective_gap"]["median"] for r in mine]
            right.plot(ks, gap, "o-", color=color, label=f"drop {name}")
        dmpc = result["baselines"].get(f"dmpc-is, drop {drop:g}")
        if dmpc:
            left.axhline(100 * (dmpc["position_error_km"] / central["position_error_km"] - 1),
                         color=color, lw=0.8, ls=":")  # fmt: skip
    left.axhspan(-5, 5, color="0.9", zorder=0, label="within 5 % (the target)")
    left.set_xscale("log")
    left.set_yscale("symlog", linthresh=10)
    left.set_xlabel("K, exchanges per step")
    left.set_ylabel("gap to CentMPC [%] (dotted: DMPC-IS's error)")
    left.legend(fontsize=7)
    right.set_xscale("log")
    right.set_yscale("log")
    right.set_xlabel("K, exchanges per step")
    right.set_ylabel("per-step objective gap (J - J*) / (J(0) - J*), median")
    right.legend(fontsize=7)
    ks = sorted({r["iterations"] for r in rows})
    for ax in (left, right):
        ax.grid(alpha=0.3, which="both")
        ax.set_xticks(ks, [str(k) for k in ks])
        ax.minorticks_off()
    fig.suptitle(f"dmpc-coop against CentMPC, paper scenario, p = {result['neighbors']}")
    fig.savefig(path, dpi=90)
    print(f"wrote {path}", file=sys.stderr)


if __name__ == "__main__":
    main()
