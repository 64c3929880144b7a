"""The secured swarm (`--secure`: Zenoh users + ACL) against the open one, same scenario.

Runs both (open first, then secured; viewer off) on the paper's scenario and reports the wall,
start-up and stepping times, the per-step wall time and their ratios, and whether both gave the
same result bit for bit.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import emit, machine  # noqa: E402

from ringmpc.orchestrator.scenario import Scenario  # noqa: E402
from ringmpc.orchestrator.swarm.supervisor import SwarmOptions, run_swarm  # noqa: E402
from ringmpc.plant.record import Traces  # noqa: E402
from ringmpc.plant.trace_file import load_traces


def one(scenario: Scenario, secure: bool, tmp: Path) -> tuple[dict, Traces]:
    out = tmp / ("secure" if secure else "open")
    result = run_swarm(scenario, out, SwarmOptions(viewer="none", secure=secure))
    traces, _ = load_traces(out / "swarm_traces.npz")
    m = result["messaging"]
    row = {
        "complete": result["complete"],
        "wall_s": m["swarm_wall_time_s"],
        "startup_s": m["startup_s"],
        "stepping_s": m["stepping_s"],
        "step_wall_ms": m["step_wall_ms"],
        "rejected": m["rejected"],
        "deadline_misses": m["deadline_misses"],
    }
    return row, traces


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--controller", default="dmpc-is")
    ap.add_argument("--steps", type=int, default=400)
    args = ap.parse_args()
    scenario = (
        Scenario().replace("controller", kind=args.controller).replace("run", steps=args.steps)
    )
    with tempfile.TemporaryDirectory() as tmp:
        plain, a = one(scenario, False, Path(tmp))
        secured, b = one(scenario, True, Path(tmp))
    emit(
        {
            "benchmark": "secure_vs_open_swarm",
            "controller": args.controller,
            "satellites": len(a.ids),
            "steps": args.steps,
            "open": plain,
            "secure": secured,
            "wall_ratio": secured["wall_s"] / plain["wall_s"],
            "stepping_ratio": secured["stepping_s"] / plain["stepping_s"],
            "same_result": bool(
                np.array_equal(a.eci_m, b.eci_m)
                and np.array_equal(a.accel_rtn_m_s2, b.accel_rtn_m_s2)
            ),
            "machine": machine(),
        }
    )


if __name__ == "__main__":
    main()
