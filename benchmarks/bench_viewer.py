"""The viewer's cost: a 35-satellite DMPC-IS swarm with --viewer none and with --viewer save.

Prints the recording's entity list with rows per entity, its size per step, and the swarm's
wall time with and without the viewer process.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import emit  # noqa: E402
from rerun.chunk import RrdReader  # noqa: E402

from orchestrator.sim.scenario import Scenario  # noqa: E402
from orchestrator.swarm.supervisor import SwarmOptions, run_swarm  # noqa: E402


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
        }
    )


if __name__ == "__main__":
    main()
