"""Experiment: DMPC-IS's step-to-step zigzag near a gap is the paper's algorithm (issue 16).

Without any fault, each satellite aims at the mean of its neighbors' previous terminal angles:
on the terminal angles that is a Jacobi iteration T(k) = W T(k - 1) with W the ring's
neighbor-averaging matrix. W's most negative eigenvalue (for p = 2, cos(2 pi floor(M/2) / M),
exactly -1 for an even number M of survivors) is a period-2 mode that decays no faster than
the ring's slowest smooth mode: the zigzag.

For each case this runs the closed loop (in process, no fault) and measures the period-2
part of the setpoints (their second difference in time, / 4: +-a for a pure (-1)^k a) and its
decay per step, fitted over the second half of the run; and it prints W's eigenvalues for the
same M and p. Prints JSON.
"""

from __future__ import annotations

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import emit  # noqa: E402

CASES = ((40, 5, 2), (40, 4, 2), (40, 5, 4))  # satellites, deorbited, p


def averaging_matrix(m: int, p: int) -> np.ndarray:
    """Row i: 1/p on the p/2 ring neighbors on each side of satellite i."""
    w = np.zeros((m, m))
    for i in range(m):
        for d in range(1, p // 2 + 1):
            w[i, (i + d) % m] += 1.0 / p
            w[i, (i - d) % m] += 1.0 / p
    return w


def period2_part(setpoints_rad: np.ndarray) -> np.ndarray:
    """rms over satellites of (s[k+1] - 2 s[k] + s[k-1]) / 4 per step k (rad)."""
    s = np.unwrap(setpoints_rad, axis=0)
    alt = 0.25 * (s[2:] - 2.0 * s[1:-1] + s[:-2])
    return np.sqrt(np.mean(alt**2, axis=1))


def one(case: tuple[int, int, int], steps: int) -> dict:
    from ringmpc.orchestrator.scenario import Scenario
    from ringmpc.orchestrator.sim.runner import run_in_process

    sats, deorbit, p = case
    scenario = (
        Scenario()
        .replace("ring", satellites=sats, deorbit=deorbit)
        .replace("controller", neighbors=p)
        .replace("run", steps=steps)
    )
    tr = run_in_process(scenario).traces
    ring = tr.active[-1]
    alt = period2_part(tr.setpoint[:, ring])
    ks = np.arange(1, len(alt) + 1)
    half = ks >= steps // 2
    decay = float(np.exp(np.polyfit(ks[half], np.log(alt[half]), 1)[0]))
    increments = np.diff(np.unwrap(tr.setpoint[:, ring], axis=0), axis=0)
    flips = float(np.mean(np.sign(increments[1:]) != np.sign(increments[:-1])))
    m = int(ring.sum())
    eig = np.sort(np.linalg.eigvalsh(averaging_matrix(m, p)))
    return {
        "satellites": sats, "survivors": m, "neighbors": p,
        "period2_rms_urad": {str(k): float(alt[k - 1] * 1e6) for k in (10, 100, 200, steps - 2)},
        "period2_decay_per_step": decay,
        "setpoint_increment_sign_flips": flips,
        "W_most_negative_eigenvalue": float(eig[0]),
        "W_slowest_smooth_eigenvalue": float(eig[-2]),
    }  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=400)
    args = ap.parse_args()
    with ProcessPoolExecutor(mp_context=get_context("spawn")) as pool:
        rows = list(pool.map(one, CASES, [args.steps] * len(CASES)))
    emit({"benchmark": "zigzag", "steps": args.steps, "cases": rows})


if __name__ == "__main__":
    main()
