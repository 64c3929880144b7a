"""Experiment: final position error and delta-v against the link-drop rate (issues 5, 16).

The lossy-link study (`ringmpc links`, orchestrator/experiments/links.py) on the paper's
scenario alone: its default variants (FD-MPC, DMPC-IS as in the paper, and the remedies of
docs/LINKS.md), independent and bursty loss, 0..60 %. Resumable in --out; prints the study's
cells as JSON and writes its report (links.md, links.json, links.png) under --out/report.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import emit  # noqa: E402


def main() -> None:
    from ringmpc.orchestrator.experiments.links import (
        LinkStudyParams,
        run_study,
        write_links_report,
    )

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scenarios", type=int, default=1, help="default 1: the paper's draw")
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--out", type=Path, default=Path("bench-out/link_drop"))
    args = ap.parse_args()
    params = LinkStudyParams(scenarios=args.scenarios, steps=args.steps)
    total, ran = run_study(params, args.out)
    written = write_links_report(args.out, params)
    cells = json.loads(written[1].read_text())["cells"]
    emit({
        "benchmark": "link_drop", "runs": total, "ran_now": ran,
        "report": [str(p) for p in written],
        "cells": [
            {k: c[k] for k in ("variant", "model", "drop")}
            | {
                "position_error_km": c["position_error_km"]["mean"],
                "delta_v_m_s": c["delta_v_m_s"]["mean"],
                "ratio_to_no_drop": (c["ratio_to_no_drop"] or {}).get("mean"),
            }
            for c in cells
        ],
    })  # fmt: skip


if __name__ == "__main__":
    main()
