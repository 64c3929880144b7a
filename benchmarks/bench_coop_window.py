"""How far must a satellite see to fly CentMPC's closed loop? A windowed CentMPC, in process.

A study for issue 43 (docs/COOPERATIVE.md, "Windows instead of exchanges"), not a controller
ringmpc ships. Each satellite solves CentMPC's joint QP (agents/central.py) on its own window:
the satellites within H hops of it in ring order, every coupling term that touches one of
them, and, for the satellites outside the window those terms name, the terminal angles they
chose at the last step (moved to this step's frame by their sensed change of angle, as
dmpc-coop's warm start does). It flies its own first input of that window's optimum. That is
what an agent could do after flooding its neighbors' states for ``--exchanges K`` exchanges
(H = (K - 1) p / 2 hops: each exchange carries what it knows p / 2 hops further), with one
step's lag beyond. ``--boundary free`` drops the terms that name an outside satellite.

A window that holds the whole ring is CentMPC exactly (tests/test_coop_window.py). Prints one
JSON document: per scenario and window, the final mean error and total input against
CentMPC's on the same run; with ``--edge-weights``, instead, the windows' step-to-step map on
an even ring (its spectral radius and fixed point) for each weight of the edge's terms.
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from pathlib import Path
from unittest import mock

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import emit  # noqa: E402

import ringmpc.agents.central_protocol as central_protocol  # noqa: E402
from ringmpc.agents.central import CentralController  # noqa: E402
from ringmpc.agents.model import THETA  # noqa: E402
from ringmpc.agents.neighbors import wrap_angle  # noqa: E402
from ringmpc.agents.qp import BOX_TOL, SparseQP  # noqa: E402
from ringmpc.messages.names import QpPath  # noqa: E402
from ringmpc.orchestrator.scenario import Scenario, build  # noqa: E402
from ringmpc.orchestrator.sim.results import summarize  # noqa: E402
from ringmpc.orchestrator.sim.runner import run_in_process  # noqa: E402


def ring_window(k: int, order: np.ndarray, hops: int) -> np.ndarray:
    """Satellite k's window: the indices within ``hops`` of it in ring order (``order``: the
    indices by angle), all of them when the window would hold the ring."""
    count = len(order)
    if 2 * hops + 1 >= count:
        return np.arange(count)
    at = int(np.flatnonzero(order == k)[0])
    return order[(at + np.arange(-hops, hops + 1)) % count]


def edge_terms(d: np.ndarray, window: np.ndarray, edge_weight: float):
    """The coupling terms (rows of D) that touch a window, the satellites outside it that
    they name, and each term's weight: ``edge_weight`` for a term that names one outside."""
    rows = np.flatnonzero(np.any(d[:, window] != 0.0, axis=1))
    outside = np.setdiff1d(np.flatnonzero(np.any(d[rows] != 0.0, axis=0)), window)
    names_outside = np.any(d[np.ix_(rows, outside)] != 0.0, axis=1)
    return rows, outside, np.where(names_outside, edge_weight, 1.0)


class WindowedCentral(CentralController):
    """CentMPC's problem on each satellite's window; outside it, last step's terminal angles."""

    hops = 8
    damping = 1.0  # share of the new terminal angle kept for the next step's boundary
    edge_weight = 1.0  # of the terms that name a satellite outside (0: ``--boundary free``)

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.last: dict[int, tuple[float, float]] = {}  # sat -> (angle then, terminal angle)
        self.window_qps: dict[bytes, SparseQP] = {}
        self.saturated_windows = 0

    def _solve(self, ids, chosen, x0s, d, c):
        m, w, gamma = self.model, self.model.w_theta, self.gamma
        count = len(ids)
        thetas = x0s[:, THETA]
        s0 = m.to_scaled_many(x0s)
        v0 = s0 @ self.k0.T
        t_free = s0 @ m.phi_theta_end
        t0 = v0 @ m.g_theta + t_free
        # what each satellite's terminal angle was last step, in this step's frame
        t_last = np.array([
            self.last[sat][1] - float(wrap_angle(thetas[k] - self.last[sat][0]))
            if sat in self.last else t0[k]
            for k, sat in enumerate(ids)
        ])  # fmt: skip
        order, v = np.argsort(thetas, kind="stable"), np.empty_like(v0)
        for k in range(count):
            window = ring_window(k, order, self.hops)
            v[k] = self._own_input(k, window, d, c, s0, v0, t0, t_last, w, gamma)
        t_chosen = v @ m.g_theta + t_free
        t_chosen = t_last + self.damping * (t_chosen - t_last) if self.last else t_chosen
        self.last = {sat: (float(thetas[k]), float(t_chosen[k])) for k, sat in enumerate(ids)}
        return v, QpPath.CLARABEL, "window", 0

    def _own_input(self, k, window, d, c, s0, v0, t0, t_last, w, gamma):
        rows, outside, weight = edge_terms(d, window, self.edge_weight)
        d_in = d[np.ix_(rows, window)]
        target = c[rows] - d[np.ix_(rows, outside)] @ t_last[outside]
        dtd = d_in.T @ (weight[:, None] * d_in)
        lhs = np.eye(len(window)) + 2.0 * gamma * w * dtd
        t = np.linalg.solve(lhs, t0[window] + 2.0 * gamma * w * (d_in.T @ (weight * target)))
        lam = 2.0 * w * (d_in.T @ (weight * (d_in @ t - target)))
        v_free = v0[window] - lam[:, None] * self.kappa[None, :]
        me = int(np.flatnonzero(window == k)[0])
        if np.max(np.abs(v_free)) <= 1.0 + BOX_TOL:
            return v_free[me]
        self.saturated_windows += 1
        key = dtd.tobytes()
        if key not in self.window_qps:
            if len(self.window_qps) > 64:
                self.window_qps.clear()
            coupling = 2.0 * w * dtd
            self.window_qps[key] = SparseQP(self.model, count=len(window), coupling=coupling)
        qp = self.window_qps[key]
        offsets = qp.theta_end_offset + qp.block * np.arange(len(window))
        q_theta = -2.0 * w * (d_in.T @ (weight * target))
        vw, _, _ = qp.solve(s0[window], dict(zip(offsets.tolist(), q_theta, strict=True)))
        if vw is None:
            return np.clip(v_free[me], -1.0, 1.0)
        return vw.reshape(len(window), -1)[me]


def window_maps(params, sats: int, neighbors: int, hops: int, edge_weight: float = 1.0):
    """On an even ring with no bound binding, t = M t_last + B t0 for the windows' terminal
    angles (c = 0): M takes in the last step's angles beyond each window, B the free terminal
    angles inside it. ``edge_weight`` scales the terms that name an outside satellite (1:
    as the windows fly; 0: ``--boundary free``). Also CentMPC's G, t = G t0."""
    ctrl = WindowedCentral(params, neighbors)
    w, gamma = ctrl.model.w_theta, ctrl.gamma
    thetas = np.arange(sats) * 2 * np.pi / sats
    _, d, _ = ctrl.graph(list(range(sats)), thetas)
    outer, inner = np.zeros((sats, sats)), np.zeros((sats, sats))
    for k in range(sats):
        window = ring_window(k, np.arange(sats), hops)  # an even ring, in index order
        me = int(np.flatnonzero(window == k)[0])
        rows, outside, weight = edge_terms(d, window, edge_weight)
        weight = weight[:, None]
        d_out = d[np.ix_(rows, outside)]
        d_in = d[np.ix_(rows, window)]
        lhs = np.eye(len(window)) + 2.0 * gamma * w * d_in.T @ (weight * d_in)
        inner[k, window] = np.linalg.inv(lhs)[me]  # satellite k's row of the window's inverse
        outer[k, outside] = inner[k, window] @ (-2.0 * gamma * w * d_in.T @ (weight * d_out))
    exact = np.linalg.inv(np.eye(sats) + 2.0 * gamma * w * d.T @ d)
    return outer, inner, exact


def map_properties(params, sats: int, neighbors: int, hops: int, edge_weight: float = 1.0):
    """From one ``window_maps``: the spectral radius of the windows' step-to-step map M (each
    satellite's terminal angle is an affine function of the terminal angles outside its
    window that it took from the last step; above 1 the windows diverge) and, where it
    converges, how far its fixed point (I - M)^-1 B is from CentMPC's G, relative, in the
    2-norm (NaN where it diverges)."""
    outer, inner, exact = window_maps(params, sats, neighbors, hops, edge_weight)
    gain = float(np.max(np.abs(np.linalg.eigvals(outer))))
    if gain >= 1.0:
        return gain, float("nan")
    fixed = np.linalg.solve(np.eye(sats) - outer, inner)
    return gain, float(np.linalg.norm(fixed - exact, 2) / np.linalg.norm(exact, 2))


def boundary_gain(params, sats: int, neighbors: int, hops: int, edge_weight: float = 1.0):
    """The spectral radius of the windows' step-to-step map (``map_properties``)."""
    return map_properties(params, sats, neighbors, hops, edge_weight)[0]


def fixed_point_error(params, sats: int, neighbors: int, hops: int, edge_weight: float):
    """The windows' fixed point against CentMPC's answer (``map_properties``)."""
    return map_properties(params, sats, neighbors, hops, edge_weight)[1]


def run(scenario: Scenario, hops: int | None, damping=1.0, boundary="last-step") -> dict:
    t0 = time.perf_counter()
    if hops is None:
        s = summarize(run_in_process(scenario))
    else:
        settings = {"hops": hops, "damping": damping,
                    "edge_weight": 0.0 if boundary == "free" else 1.0}  # fmt: skip
        windowed = type("Windowed", (WindowedCentral,), settings)
        with mock.patch.object(central_protocol, "CentralController", windowed):
            s = summarize(run_in_process(scenario))
    return {
        "position_error_km": s["position_error_km"]["mean"],
        "total_input": s["total_input"],
        "wall_s": round(time.perf_counter() - t0, 2),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sats", type=int, default=40)
    ap.add_argument("--deorbit", type=int, default=5)
    ap.add_argument("--seeds", type=int, nargs="+", default=[100])
    ap.add_argument("--neighbors", type=int, nargs="+", default=[2])
    ap.add_argument("--exchanges", type=int, nargs="+", default=[10],
                    help="K: the window is (K - 1) p / 2 hops")  # fmt: skip
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--boundary", choices=("last-step", "free"), default="last-step",
                    help="outside the window: last step's terminal angles, or no term")  # fmt: skip
    ap.add_argument("--damping", type=float, default=1.0,
                    help="the share of a new terminal angle the boundary takes on")  # fmt: skip
    ap.add_argument("--edge-weights", type=float, nargs="+", metavar="W",
                    help="instead of runs: the windows' map on an even ring of the survivors "
                         "with the edge's terms weighted by each W")  # fmt: skip
    args = ap.parse_args()
    rows, survivors = [], args.sats - args.deorbit
    if args.edge_weights:
        params = build(Scenario()).params
        for p, k, weight in itertools.product(args.neighbors, args.exchanges, args.edge_weights):
            hops = (k - 1) * p // 2
            gain, off = map_properties(params, survivors, p, hops, weight)
            rows.append({"neighbors": p, "exchanges": k, "hops": hops, "edge_weight": weight,
                         "boundary_gain": gain, "fixed_point_error": off})  # fmt: skip
        emit({"sats": survivors, "maps": rows})
        return
    for seed in args.seeds:
        for p in args.neighbors:
            base = Scenario().replace("run", steps=args.steps)
            base = base.replace("ring", satellites=args.sats, deorbit=args.deorbit, seed=seed)
            base = base.replace("controller", kind="centmpc", neighbors=p)
            central, params = run(base, None), build(base).params
            for k in args.exchanges:
                hops = (k - 1) * p // 2
                row = run(base, hops, args.damping, args.boundary)
                row |= {"seed": seed, "neighbors": p, "exchanges": k, "hops": hops,
                        "boundary_gain": boundary_gain(params, survivors, p, hops)
                        if 2 * hops + 1 < survivors else 0.0,
                        "error_vs_centmpc": row["position_error_km"] / central["position_error_km"],
                        "input_vs_centmpc": row["total_input"] / central["total_input"],
                        "centmpc": central}  # fmt: skip
                rows.append(row)
                print(f"seed {seed} p={p} K={k} ({hops} hops): error "
                      f"{row['error_vs_centmpc']:.3f}x input {row['input_vs_centmpc']:.3f}x",
                      file=sys.stderr)  # fmt: skip
    emit({"sats": args.sats, "deorbit": args.deorbit, "steps": args.steps, "runs": rows})


if __name__ == "__main__":
    main()
