"""The scaling study of docs/SCALING.md (issue 14): prints one JSON document.

``rings``: one ring of N = 40 ... 1280 satellites, 1/8 of them failed (the paper's 5 of 40),
each controller run in-process by ``ringmpc run`` in a child process; the optimization time
per step and per satellite (the paper's Table 4 measure), the wall and the peak memory. A
controller whose run outlasts ``--budget-s`` is stopped there and not tried at larger N.

``joint``: CentMPC's joint QP through Clarabel at each N, against the local QP's.

``shell``: the 1584-satellite Walker shell (scenarios/walker-1584.toml) in-process (wall, per
satellite-step beside the paper's 40-satellite ring, peak memory) and, with ``--swarm K``, as a
swarm of K agents per process (wall, per-step median / p95, messages, the tree's memory, the
recording's size per step).

    python benchmarks/bench_scale.py rings --figure docs/figures/scaling.png
    python benchmarks/bench_scale.py shell --swarm 753
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import emit  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RINGS = (40, 80, 160, 320, 640, 1280)
CONTROLLERS = ("fd-mpc", "dmpc-is", "centmpc")
SHELL = ROOT / "scenarios" / "walker-1584.toml"


def ringmpc(args: list[str], timeout_s: float) -> tuple[dict | None, float, float]:
    """(result.json or None if stopped at the budget, wall s, the child's peak RSS MiB)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        [sys.executable, "-m", "ringmpc.orchestrator", *args], cwd=ROOT,
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    while True:  # reaped here, not by Popen, so its own rusage comes back
        pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
        if pid:
            break
        if time.perf_counter() - t0 > timeout_s:
            proc.kill()
            os.wait4(proc.pid, 0)
            return None, time.perf_counter() - t0, 0.0
        time.sleep(0.2)
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise RuntimeError(f"ringmpc {' '.join(args)} exited with {proc.returncode}")
    out = Path(args[args.index("--out") + 1]) / "result.json"
    return json.loads(out.read_text()), time.perf_counter() - t0, usage.ru_maxrss / 1024.0


def rings(args) -> dict:
    if args.plot_only:
        docs = [json.loads(Path(p).read_text()) for p in args.plot_only]
        rows = next(d for d in docs if d["benchmark"] == "scaling_rings")
        joint_rows = next((d["rows"] for d in docs if d["benchmark"] == "scaling_joint_qp"), None)
        figure(rows["rows"], args.figure, joint_rows)
        return rows
    rows, gave_up = [], set()
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.sizes:
            for kind in args.controllers:
                if kind in gave_up:
                    continue
                out = Path(tmp) / f"{kind}-{n}"
                flags = ["run", "--sats", str(n), "--deorbit", str(n // 8), "--controller", kind]
                flags += ["--steps", str(args.steps), "--out", str(out)]
                result, wall, peak = ringmpc(flags, args.budget_s)
                row = {"satellites": n, "controller": kind, "wall_s": wall}
                if result is None:
                    gave_up.add(kind)
                    row["stopped_at_budget_s"] = args.budget_s
                else:
                    survivors = len(result["survivors"])
                    opt = result["optimization_time_s"]
                    row |= {
                        "survivors": survivors,
                        "optimization_time_s": opt,
                        "optimization_per_step_ms": opt / args.steps * 1e3,
                        "optimization_per_satellite_step_us": opt / args.steps / survivors * 1e6,
                        "run_wall_s": result["wall_time_s"],
                        "qp_median_ms": result["qp"]["median_ms"],
                        "clarabel_share": result["qp"]["paths"].get("clarabel", 0)
                        / max(result["qp"]["solves"], 1),
                        "position_error_km": result["position_error_km"]["mean"],
                        "peak_rss_mb": peak,
                    }
                rows.append(row)
                print(json.dumps(row), file=sys.stderr, flush=True)
    if args.figure:
        figure(rows, args.figure)
    return {"benchmark": "scaling_rings", "steps": args.steps, "budget_s": args.budget_s,
            "rows": rows}  # fmt: skip


def figure(rows: list[dict], path: str, joint_rows: list[dict] | None = None) -> None:
    """Left: how long a step's decision takes where it is made (CentMPC: the station's joint
    solve; FD-MPC, DMPC-IS: one satellite's own, all in parallel). Right: the computing all
    satellites do per step together (the in-process sum)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for kind in CONTROLLERS:
        mine = [r for r in rows if r["controller"] == kind and "optimization_time_s" in r]
        if not mine:
            continue
        n = [r["satellites"] for r in mine]
        latency = [
            r["optimization_per_step_ms"]
            if kind == "centmpc"
            else r["optimization_per_satellite_step_us"] / 1e3
            for r in mine
        ]
        axes[0].loglog(n, latency, "o-", label=f"{kind} (run)")
        axes[1].loglog(n, [r["optimization_per_step_ms"] for r in mine], "o-", label=kind)
    if joint_rows:
        n = [r["satellites"] for r in joint_rows]
        axes[0].loglog(n, [r["joint_solve_ms"] for r in joint_rows], "s--",
                       label="centmpc joint QP, Clarabel")  # fmt: skip
        axes[0].loglog(n, [r["local_solve_ms_median"] for r in joint_rows], "s--",
                       label="one local QP, Clarabel")  # fmt: skip
    axes[0].set(xlabel="satellites in the ring", ylabel="decision time per step (ms)",
                title="where the decision is made")  # fmt: skip
    axes[1].set(xlabel="satellites in the ring", ylabel="optimization per step, all (ms)",
                title="all satellites' computing together")  # fmt: skip
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("One ring, 1/8 failed, 400 steps: centralized against distributed")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def joint(args) -> dict:
    """CentMPC's joint QP through Clarabel (the path a saturated step takes), one ring of N at
    its first step, against one satellite's local QP through Clarabel: what the paper's claim
    that the centralized problem outgrows the distributed ones is about. The runs above rarely
    take this path at large N (1/8 failed at random leaves small gaps: the exact box-free
    shortcut, a dense M x M solve, does the step)."""
    import numpy as np

    from ringmpc.agents.central import CentralController
    from ringmpc.agents.qp import LocalQP, ScaledModel
    from ringmpc.orchestrator.scenario import Scenario, build
    from ringmpc.orchestrator.sim.runner import make_plant

    rows = []
    for n in args.sizes:
        scenario = Scenario().replace("ring", satellites=n, deorbit=n // 8)
        plant = make_plant(scenario)
        x0s, ids = plant.cylindrical(), plant.ids
        ctrl = CentralController(build(scenario).params, scenario.controller.neighbors)
        chosen, d, c = ctrl.graph(ids, x0s[:, 1])
        m = ctrl.model
        s0 = m.to_scaled_many(x0s)
        t0 = time.perf_counter()
        sparse = ctrl._sparse_for(ids, chosen, d.T @ d)
        sparse.solver  # noqa: B018  (made at its first use: built here, timed as the build)
        build_s = time.perf_counter() - t0
        offsets = sparse.theta_end_offset + sparse.block * np.arange(len(ids))
        q = dict(zip(offsets.tolist(), -2.0 * m.w_theta * (d.T @ c), strict=True))
        solves = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            v, status, _iters = sparse.solve(s0, q)
            solves.append(time.perf_counter() - t0)
        local = LocalQP(ScaledModel(build(scenario).params))
        local_s = []
        for k in range(len(ids)):
            t0 = time.perf_counter()
            local.solve_clarabel(s0[k], float(c[k]))
            local_s.append(time.perf_counter() - t0)
        row = {
            "satellites": n, "survivors": len(ids), "variables": sparse.block * len(ids),
            "joint_build_s": build_s, "joint_solve_ms": min(solves) * 1e3, "status": status,
            "local_solve_ms_median": float(np.median(local_s)) * 1e3,
            "local_solves_all_ms": float(np.sum(local_s)) * 1e3,
        }  # fmt: skip
        rows.append(row)
        print(json.dumps(row), file=sys.stderr, flush=True)
    return {"benchmark": "scaling_joint_qp", "rows": rows}


def shell(args) -> dict:
    doc: dict = {"benchmark": "scaling_shell", "scenario": str(SHELL.relative_to(ROOT))}
    with tempfile.TemporaryDirectory() as tmp:
        if not args.skip_in_process:
            out = Path(tmp) / "run"
            result, wall, peak = ringmpc(["run", "--scenario", str(SHELL), "--out", str(out)], 3600)
            steps, sats = result["steps"], len(result["survivors"])
            ring_out = Path(tmp) / "ring"
            ring, _, _ = ringmpc(["run", "--controller", "dmpc-is", "--out", str(ring_out)], 3600)
            per_ring = ring["wall_time_s"] / ring["steps"] / len(ring["survivors"])
            per_shell = result["wall_time_s"] / steps / sats
            doc["in_process"] = {
                "satellites": sats, "steps": steps, "run_wall_s": result["wall_time_s"],
                "command_wall_s": wall, "per_step_ms": result["wall_time_s"] / steps * 1e3,
                "per_satellite_step_us": per_shell * 1e6,
                "paper_ring_per_satellite_step_us": per_ring * 1e6,
                "ratio_to_paper_ring": per_shell / per_ring, "peak_rss_mb": peak,
                "position_error_km": result["position_error_km"],
                "delta_v_m_s": result["delta_v_m_s"],
            }  # fmt: skip
            print(json.dumps(doc["in_process"]), file=sys.stderr, flush=True)
        if args.swarm:
            out = Path(tmp) / "swarm"
            flags = ["swarm", "--scenario", str(SHELL), "--agents-per-process", str(args.swarm)]
            flags += ["--viewer", args.viewer, "--out", str(out), "--steps", str(args.steps)]
            flags += ["--hosts", str(args.hosts)]
            result, wall, _ = ringmpc(flags, 7200)
            msg = result["messaging"]
            recording = out / "recording.rrd"
            doc["swarm"] = {
                "agents_per_process": args.swarm, "hosts": args.hosts, "viewer": args.viewer,
                "steps": msg["steps_completed"], "processes": msg["processes"],
                "swarm_wall_s": msg["swarm_wall_time_s"], "startup_s": msg["startup_s"],
                "step_wall_ms": msg["step_wall_ms"], "phases_ms": msg["step_phases_ms"],
                "messages_per_step": msg["messages_per_step"],
                "bytes_per_step": msg["bytes_sent"] / max(msg["steps_completed"], 1),
                "deadline_misses": msg["deadline_misses"], "tree_pss_mb": tree_pss_mb(msg),
                "recording_bytes_per_step": recording.stat().st_size / (msg["steps_completed"] + 1)
                if recording.exists() else None,
                "position_error_km": result["position_error_km"],
            }  # fmt: skip
    return doc


def tree_pss_mb(msg: dict) -> float:
    """Every process's PSS once: a hosted agent reports its process's, shared K ways."""
    total = sum(u.get("pss_mb") or 0.0 for u in msg["routers"].values())
    for name, usage in msg["nodes"].items():
        share = usage.get("agents_in_process", 1) if name.startswith("agent") else 1
        total += (usage.get("pss_mb") or 0.0) / share
    return total


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    sub = ap.add_subparsers(dest="study", required=True)
    r = sub.add_parser("rings")
    r.add_argument("--sizes", type=lambda t: [int(x) for x in t.split(",")], default=RINGS)
    r.add_argument("--controllers", type=lambda t: t.split(","), default=CONTROLLERS)
    r.add_argument("--steps", type=int, default=400)
    r.add_argument("--budget-s", type=float, default=600.0)
    r.add_argument("--figure", help="write the figure here (PNG)")
    r.add_argument("--plot-only", nargs="+", metavar="JSON",
                   help="redraw --figure from this run's JSON (and the joint study's)")  # fmt: skip
    j = sub.add_parser("joint")
    j.add_argument("--sizes", type=lambda t: [int(x) for x in t.split(",")], default=RINGS)
    j.add_argument("--repeats", type=int, default=3)
    s = sub.add_parser("shell")
    s.add_argument("--swarm", type=int, default=0, metavar="K", help="agents per process")
    s.add_argument("--hosts", type=int, default=1)
    s.add_argument("--viewer", default="save")
    s.add_argument("--steps", type=int, default=400)
    s.add_argument("--skip-in-process", action="store_true")
    args = ap.parse_args()
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    emit({"rings": rings, "joint": joint, "shell": shell}[args.study](args))


if __name__ == "__main__":
    main()
