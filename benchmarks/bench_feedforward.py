"""Study: drag and solar pressure modelled on board and cancelled by the thrust
(``controller.feedforward``, agents/feedforward.py; docs/FIDELITY.md, "Forces modelled on
board"), on rings it was not developed on.

The feed-forward was built on the 12-satellite ring at 53 deg and the shipped Walker shell
(benchmarks/bench_inclined.py). Here: other ring sizes, deorbit sets, inclinations and the
equator, every force on; then the on-board model made wrong: its density 30 % low or high,
and each satellite's drag area spread by 20 % (plant.ballistic_spread) while the model keeps
the nominal one. For each case: the final spacing error (of the mean states under mean
guidance) against the case's two-body run, with the feed-forward off and on; the delta-v
against the two-body run's plus drag's own; the station keeping of the last quarter.

    python benchmarks/bench_feedforward.py [--steps 400]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import emit  # noqa: E402

EVERY_FORCE = ["two-body", "zonal", "drag", "srp", "sun", "moon"]
CASES = {
    "24 satellites, 53 deg, 5 and 13 deorbited": {
        "ring.satellites": 24, "ring.deorbit_ids": [5, 13], "ring.deorbit": 2,
        "orbit.inclination_deg": 53.0,
    },
    "12 satellites, 97.4 deg at 500 km, 7 deorbited": {
        "ring.satellites": 12, "ring.deorbit_ids": [7], "ring.deorbit": 1,
        "orbit.inclination_deg": 97.4, "orbit.altitude_m": 500e3,
    },
    "12 satellites on the equator, 3 deorbited": {
        "ring.satellites": 12, "ring.deorbit_ids": [3], "ring.deorbit": 1,
    },
    "40 satellites, 70 deg, 3 drawn with seed 7": {
        "ring.satellites": 40, "ring.deorbit": 3, "ring.seed": 7,
        "orbit.inclination_deg": 70.0, "controller.neighbors": 4,
    },
}  # fmt: skip
BASE = {"orbit.altitude_m": 550e3, "controller.kind": "dmpc-is", "controller.neighbors": 2}
WRONG = {  # the on-board model made wrong, on the 12-satellite ring at 53 deg
    "density 30 % low": {"controller.feedforward_density_scale": 0.7},
    "density 30 % high": {"controller.feedforward_density_scale": 1.3},
    "drag areas spread 20 %, nothing on board": {
        "plant.ballistic_spread": 0.2, "controller.feedforward": [],
    },
    "drag areas spread 20 %": {"plant.ballistic_spread": 0.2},
}  # fmt: skip
RING_53 = {"ring.satellites": 12, "ring.deorbit_ids": [3], "ring.deorbit": 1,
           "orbit.inclination_deg": 53.0}  # fmt: skip


def fly(fields: dict) -> dict:
    from ringmpc.orchestrator.scenario import Scenario, build
    from ringmpc.orchestrator.sim.results import summarize
    from ringmpc.orchestrator.sim.runner import run_in_process

    result = summarize(run_in_process(build(Scenario().with_fields(fields))))
    error = result.get("mean_elements", {}).get("position_error_km") or result["position_error_km"]
    keeping = result.get("station_keeping", {})
    return {
        "error_m": error["mean"] * 1e3,
        "delta_v_m_s": result["delta_v_m_s"],
        "drag_delta_v_m_s": keeping.get("drag_delta_v_m_s", 0.0),
        "station_keeping_m_s_per_sat_year": keeping.get("delta_v_m_s_per_sat_year"),
        "guidance": result["guidance"],
    }


def case(fields: dict, variants: dict) -> dict:
    two_body = fly(fields | {"plant.forces": ["two-body"]})
    out = {"two-body": two_body}
    for name, extra in variants.items():
        r = fly(fields | {"plant.forces": EVERY_FORCE} | extra)
        r["error_vs_two_body"] = r["error_m"] / two_body["error_m"]
        r["delta_v_vs_two_body_plus_drag"] = r["delta_v_m_s"] / (
            two_body["delta_v_m_s"] + r["drag_delta_v_m_s"]
        )
        out[name] = r
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=400)
    args = p.parse_args()
    steps = {"run.steps": args.steps}
    on_off = {"nothing on board": {"controller.feedforward": []}, "drag and srp on board": {}}
    study = {
        "unseen rings": {
            name: case(BASE | fields | steps, on_off) for name, fields in CASES.items()
        },
        "a wrong on-board model (12 satellites, 53 deg)": case(
            BASE | RING_53 | steps, on_off | WRONG
        ),
    }
    emit(study)


if __name__ == "__main__":
    main()
