"""The scaling study of docs/SCALING.md (issue 14): prints one JSON document.

``rings``: one ring of N = 40 ... 1280 satellites, 1/8 of them failed (the paper's 5 of 40),
each controller run in-process by ``ringmpc run`` in a child process; the optimization time
per step and per satellite (the paper's Table 4 measure), the wall and the peak memory. A
controller whose run outlasts ``--budget-s`` is stopped there and not tried at larger N.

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
        [sys.executable, "-m", "orchestrator", *args], cwd=ROOT,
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


def figure(rows: list[dict], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for kind in CONTROLLERS:
        mine = [r for r in rows if r["controller"] == kind and "optimization_time_s" in r]
        if not mine:
            continue
        n = [r["satellites"] for r in mine]
        axes[0].loglog(n, [r["optimization_per_step_ms"] for r in mine], "o-", label=kind)
        axes[1].semilogx(
            n, [r["optimization_per_satellite_step_us"] for r in mine], "o-", label=kind
        )
    axes[0].set(xlabel="satellites in the ring", ylabel="optimization time per step (ms)")
    axes[1].set(xlabel="satellites in the ring", ylabel="per satellite and step (us)")
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    fig.suptitle("One ring, 1/8 failed: centralized against distributed optimization time")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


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
    s = sub.add_parser("shell")
    s.add_argument("--swarm", type=int, default=0, metavar="K", help="agents per process")
    s.add_argument("--hosts", type=int, default=1)
    s.add_argument("--viewer", default="save")
    s.add_argument("--steps", type=int, default=400)
    s.add_argument("--skip-in-process", action="store_true")
    args = ap.parse_args()
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    emit(rings(args) if args.study == "rings" else shell(args))


if __name__ == "__main__":
    main()
