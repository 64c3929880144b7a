"""How fast dmpc-coop's exchanges converge, mode by mode (issue 43; docs/COOPERATIVE.md).

When no thrust bound binds, one exchange of dmpc-coop (agents/cooperative.py) is a linear map
of the edges' consensus values and duals. On a uniform ring it commutes with the ring's
rotation, so each Fourier mode of wavenumber theta (a pattern around the ring) converges on its
own, at the rate of the largest eigenvalue of a 2p x 2p block. This script builds those blocks
from ``ring_exchange``, the exchange written over whole arrays (tests/test_coop_spectrum.py
checks it against the agents' own updates), and prints per p, as JSON:

- ``exchanges_per_efold``: exchanges for the slowest mode's error to fall by e, at the
  default penalty rho0 = sqrt(w / gamma) and at the fastest penalty of a scan;
- the slowest mode's wavenumber at rho0, and the fastest penalty as rho p / rho0.

The weights are the scenario's (``--altitude-m``, the default MPC weights). The number of
satellites does not enter: the slowest mode is the ring's common mode (theta = 0), so the rate
holds for a ring of any size.

    python benchmarks/bench_coop_spectrum.py [--neighbors 2 4 6 8 10] [--relax 1.8]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import emit  # noqa: E402


def ring_exchange(zc, uc, t_alone, c, w, gamma, rho, relax):
    """One box-free exchange of every agent of a ring, on arrays: ``zc[i, a]``, ``uc[i, a]``
    are agent i's consensus value and scaled dual of its copy of neighbor a's terminal angle
    (a over the offsets -h..-1, 1..h), ``t_alone[i]`` the terminal angle of its box-free optimum
    alone (t0), ``c[i]`` its neighbors' mean offset. Returns (zc, uc, t) after the exchange.
    The holder's edge is the truth, so the owner's copy of the edge is read from the holder's
    (as ``CoopAgent.absorb`` does with ``coop_edges = "holder"``)."""
    n, p = zc.shape
    h = p // 2
    offsets = np.array([*range(-h, 0), *range(1, h + 1)])
    owner = (np.arange(n)[:, None] + offsets[None, :]) % n  # owner[i, a]
    back = p - 1 - np.arange(p)  # the reverse edge's column: offset -d
    z_own, u_own = zc[owner, back[None, :]], -uc[owner, back[None, :]]
    r, q = zc - uc, z_own - u_own
    shrink = 1.0 + 2.0 * w / (rho * p)
    w_eff, target = w / shrink, c + r.mean(axis=1)
    alpha = 2.0 * w_eff + rho * p
    beta = 2.0 * w_eff * target + rho * q.sum(axis=1)
    t = (t_alone + beta * gamma) / (1.0 + alpha * gamma)
    copies = r + (2.0 * w * (t - target) / shrink / (rho * p))[:, None]
    a, b = relax, 1.0 - relax
    copy_side, owner_side = a * copies + b * zc, a * t[owner] + b * zc
    z = 0.5 * (copy_side + owner_side)
    return z, uc + copy_side - z, t


def mode_rates(p: int, w: float, gamma: float, rho: float, relax: float, modes: int = 64):
    """Largest |eigenvalue| of one exchange for wavenumbers 0..pi (``modes + 1`` of them),
    from the exchange applied to Bloch waves on a ring of ``2 * modes`` agents."""
    n = 2 * modes
    zeros = np.zeros(n)
    out = []
    for k in range(modes + 1):
        wave = np.exp(2j * np.pi * k * np.arange(n) / n)
        block = np.zeros((2 * p, 2 * p), complex)
        for col in range(2 * p):
            zc, uc = np.zeros((n, p), complex), np.zeros((n, p), complex)
            (zc if col < p else uc)[:, col % p] = wave
            z, u, _ = ring_exchange(zc, uc, zeros, zeros, w, gamma, rho, relax)
            block[:, col] = np.concatenate([z[0], u[0]])  # agent 0: the wave's amplitude
        out.append(float(np.abs(np.linalg.eigvals(block)).max()))
    return np.pi * np.arange(modes + 1) / modes, np.array(out)


def efolds(rates: np.ndarray) -> float:
    worst = float(rates.max())
    return math.inf if worst >= 1.0 else -1.0 / math.log(worst)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--neighbors", type=int, nargs="+", default=[2, 4, 6, 8, 10])
    ap.add_argument("--relax", type=float, default=1.8)
    ap.add_argument("--altitude-m", type=float, default=550e3)
    args = ap.parse_args(argv)

    from ringmpc.agents.cooperative import penalty_terms
    from ringmpc.agents.params import MpcParams
    from ringmpc.agents.qp import scaled_model

    radius = 6378137.0 + args.altitude_m
    model = scaled_model(MpcParams(radius, math.sqrt(3.986004418e14 / radius**3)))
    w, gamma = penalty_terms(model)
    rho0 = math.sqrt(w / gamma)
    rows = []
    for p in args.neighbors:
        scan = {s: efolds(mode_rates(p, w, gamma, s * rho0 / p, args.relax)[1])
                for s in np.geomspace(0.5, 4.0, 22)}  # fmt: skip
        best = min(scan, key=scan.get)
        theta, rates = mode_rates(p, w, gamma, rho0, args.relax)
        rows.append({
            "neighbors": p,
            "exchanges_per_efold": {"rho0": efolds(rates), "best_of_scan": scan[best]},
            "slowest_mode_rad": float(theta[int(np.argmax(rates))]),
            "best_rho_times_p_over_rho0": float(best),
        })  # fmt: skip
    emit({"w": w, "gamma": gamma, "rho0": rho0, "relax": args.relax, "rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
