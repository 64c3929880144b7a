"""The viewer's cost: a 35-satellite DMPC-IS swarm with --viewer none and with --viewer save.

Prints the recording's entity list with rows per entity, its size per step, the swarm's wall
time with and without the viewer process, and what the logging alone costs: a run's truths,
commands and plans logged into a saved recording in this process, the calling thread's CPU per
step (the Rerun part of the viewer's CPU; the rest is its messages).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import emit  # noqa: E402
from rerun.chunk import RrdReader  # noqa: E402

from ringmpc.orchestrator.scenario import (
    Scenario,  # noqa: E402
    build,
)
from ringmpc.orchestrator.sim.runner import run_in_process  # noqa: E402
from ringmpc.orchestrator.swarm.supervisor import SwarmOptions, run_swarm  # noqa: E402


def entity_rows(path: Path) -> dict[str, int]:
    rows: Counter = Counter()
    for chunk in RrdReader(str(path)).stream():
        rows[str(chunk.entity_path)] += chunk.num_rows
    return dict(sorted(rows.items()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=400)
    args = ap.parse_args()
    scenario = Scenario().replace("run", steps=args.steps)
    walls = {}
    with tempfile.TemporaryDirectory() as tmp:
        for mode in ("none", "save"):
            result = run_swarm(scenario, Path(tmp) / mode, SwarmOptions(viewer=mode))
            walls[mode] = {
                "wall_s": result["messaging"]["swarm_wall_time_s"],
                "stepping_s": result["messaging"]["stepping_s"],
                "step_wall_ms": result["messaging"]["step_wall_ms"],
            }
        recording = Path(tmp) / "save" / "recording.rrd"
        rows = entity_rows(recording)
        size = recording.stat().st_size
        alone = logging_alone(scenario, Path(tmp) / "alone.rrd")
    emit(
        {
            "benchmark": "viewer",
            "satellites": 35,
            "steps": args.steps,
            "entities": rows,
            "recording_bytes": size,
            "recording_kib_per_step": size / 1024 / args.steps,
            "swarm_without_viewer": walls["none"],
            "swarm_with_viewer_save": walls["save"],
            "wall_overhead_ratio": walls["save"]["wall_s"] / walls["none"]["wall_s"],
            "stepping_overhead_ratio": walls["save"]["stepping_s"] / walls["none"]["stepping_s"],
            "logging_alone": alone,
        }
    )


def logging_alone(scenario: Scenario, path: Path) -> dict:
    """The viewer's Rerun calls for every step of an in-process run (its truths and commands;
    for plans, each satellite's next Np states), timed by this thread's CPU clock, ms/step."""
    from ringmpc.orchestrator.viewer.ring_view import RingLogger, open_recording

    traces = run_in_process(scenario).traces
    steps, horizon = scenario.run.steps, scenario.controller.horizon
    rec = open_recording("bench", path)
    view = RingLogger(rec, build(scenario).reference, scenario.controller.dt_s)
    ids = list(traces.ids)
    view.log_static(
        scenario.ring.satellites, ids, sorted(set(range(scenario.ring.satellites)) - set(ids))
    )
    spent = {"truth": 0.0, "commands": 0.0, "plans": 0.0}
    for k in range(steps):
        on, cyl = traces.active[k], traces.cyl[k]
        ahead = traces.cyl[np.minimum(np.arange(k + 1, k + 1 + horizon), steps)]  # (Np, M, 6)
        plans = {sat: ahead[:, col] for col, sat in enumerate(ids) if on[col]}
        t0 = time.thread_time()
        view.log_truth(k, traces.eci_m[k], cyl, on)
        t1 = time.thread_time()
        view.log_commands(
            k, traces.accel_rtn_m_s2[k], traces.setpoint[k], cyl[:, 1],
            traces.step_solve_s[k], 0, 0, on,
        )  # fmt: skip
        t2 = time.thread_time()
        view.log_plans(k, plans)
        t3 = time.thread_time()
        for name, dt in zip(spent, (t1 - t0, t2 - t1, t3 - t2), strict=True):
            spent[name] += dt
    view.rec.flush()
    per_step = {name: 1e3 * s / steps for name, s in spent.items()}
    return {"cpu_ms_per_step": per_step, "total_cpu_ms_per_step": sum(per_step.values())}


if __name__ == "__main__":
    main()
