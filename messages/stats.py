"""The summaries of timings that nodes report in their stats and the swarm's result holds.
Numpy only: the orchestrator loads it to write a result after the nodes are gone."""

from __future__ import annotations

import numpy as np


def quantiles(values) -> dict[str, float | None]:
    """Median, p95 and max of ``values`` (None for each when there are none)."""
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return {"median": None, "p95": None, "max": None}
    return {
        "median": float(np.median(values)),
        "p95": float(np.percentile(values, 95)),
        "max": float(np.max(values)),
    }
