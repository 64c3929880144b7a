"""CentMPC: one joint QP for the whole ring (paper eq. 11), as a ground station would solve it.

theta_bar_i is the mean of the neighbors' *decision* variables theta_j(Np), so the terminal
cost alpha_end alpha_theta |D t - c|^2 couples the satellites, with t the terminal angles
measured from each satellite's own start, D = I - (neighbor averaging) and c the mean
neighbor offsets now. Everything else is each satellite's own local cost.

Box-free path: the per-satellite Hessian H0 is the same for every satellite, so the coupled
minimiser reduces to one M x M solve on the terminal angles. If it violates the box, Clarabel
solves the joint sparse QP (built once per neighbor graph, then updated).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import scipy.linalg as la

from ringmpc.agents.controllers import Decision, PlanPredictor
from ringmpc.agents.model import THETA
from ringmpc.agents.neighbors import Neighbors, neighbor_offsets, select_neighbors
from ringmpc.agents.params import MpcParams
from ringmpc.agents.qp import (
    BOX_TOL,
    NV,
    QpSolution,
    ScaledModel,
    SparseQP,
    scaled_model,
)
from ringmpc.messages.names import QpPath


class CentralController:
    """Solves for every satellite at once from every sensed state."""

    def __init__(
        self, params: MpcParams, neighbors: int, model: ScaledModel | None = None, planes=()
    ):
        """``planes``: a Walker shell's satellites by plane (id lists); each plane is a ring
        of its own, its joint QP solved apart. Empty: the one ring."""
        self.neighbors = neighbors
        self.planes = tuple(tuple(int(i) for i in plane) for plane in planes)
        self.model = m = model or scaled_model(params)
        self.predictor = PlanPredictor(params)
        chol = la.cho_factor(m.h0)
        self.k0 = -la.cho_solve(chol, m.q0_x)  # (2Np, 4): V0 = S0 @ k0.T
        self.kappa = la.cho_solve(chol, m.g_theta)  # H0^-1 g
        self.gamma = float(m.g_theta @ self.kappa)
        self._sparse: dict[tuple, SparseQP] = {}  # by (ids, neighbor sets): one per plane

    def graph(self, ids, thetas) -> tuple[list[Neighbors], np.ndarray, np.ndarray]:
        """Neighbor sets, the averaging operator D = I - Avg (M, M) and offsets c (M,)."""
        count = len(ids)
        index = {sat: k for k, sat in enumerate(ids)}
        chosen, c = [], np.zeros(count)
        d = np.eye(count)
        order = np.argsort(thetas, kind="stable")
        position = np.empty(count, dtype=int)
        position[order] = np.arange(count)
        reach = self.neighbors // 2 + 1  # candidates around each satellite in ring order
        for k in range(count):
            near = {int(order[(position[k] + s) % count]) for s in range(-reach, reach + 1)}
            others = {ids[j]: thetas[j] for j in near if j != k}
            nb = select_neighbors(thetas[k], others, self.neighbors)
            chosen.append(nb)
            if nb.ids:
                c[k] = float(np.mean(neighbor_offsets(thetas[k], others, nb)))
                for j in nb.ids:
                    d[k, index[j]] -= 1.0 / len(nb.ids)
        return chosen, d, c

    def decide_all(self, states: Mapping[int, np.ndarray]) -> dict[int, Decision]:
        """states {id: (6,)} of every controlled satellite -> {id: Decision}."""
        if not self.planes:
            return self._decide_ring(states)
        out: dict[int, Decision] = {}
        for plane in self.planes:
            mine = {sat: states[sat] for sat in plane if sat in states}
            if mine:
                out.update(self._decide_ring(mine))
        return out

    def _decide_ring(self, states: Mapping[int, np.ndarray]) -> dict[int, Decision]:
        ids = sorted(states)
        x0s = np.array([states[i] for i in ids])
        thetas = x0s[:, THETA]
        chosen, d, c = self.graph(ids, thetas)
        v, path, status, iters = self._solve(ids, chosen, x0s, d, c)
        out = {}
        for k, sat in enumerate(ids):
            vi = v[k].reshape(-1, NV)
            out[sat] = Decision(
                accel_rtn_m_s2=self.predictor.accel(vi),
                plan=self.predictor.plan(x0s[k], vi),
                setpoint_theta_rad=float(thetas[k] + c[k]),
                neighbors=chosen[k],
                qp=QpSolution(vi, path, status, iters),
            )
        return out

    def _solve(self, ids, chosen, x0s, d, c):
        m, w = self.model, self.model.w_theta
        s0 = m.to_scaled_many(x0s)
        v0 = s0 @ self.k0.T
        t0 = v0 @ m.g_theta + s0 @ m.phi_theta_end
        dtd = d.T @ d
        lhs = np.eye(len(ids)) + 2.0 * self.gamma * w * dtd
        t = np.linalg.solve(lhs, t0 + 2.0 * self.gamma * w * (d.T @ c))
        lam = 2.0 * w * (d.T @ (d @ t - c))
        v_free = v0 - lam[:, None] * self.kappa[None, :]
        if np.max(np.abs(v_free)) <= 1.0 + BOX_TOL:
            return v_free, QpPath.UNCONSTRAINED, "box-free", 0
        sparse = self._sparse_for(ids, chosen, dtd)
        offsets = sparse.theta_end_offset + sparse.block * np.arange(len(ids))
        q_theta = -2.0 * w * (d.T @ c)
        v, status, iters = sparse.solve(s0, dict(zip(offsets.tolist(), q_theta, strict=True)))
        if v is None:
            return np.clip(v_free, -1.0, 1.0), QpPath.FALLBACK, status, iters
        return v.reshape(len(ids), -1), QpPath.CLARABEL, status, iters

    def _sparse_for(self, ids, chosen, dtd) -> SparseQP:
        key = (tuple(ids), tuple(nb.ids for nb in chosen))
        if key not in self._sparse:
            if len(self._sparse) > len(self.planes):  # the graph changed: build afresh
                self._sparse.clear()
            coupling = 2.0 * self.model.w_theta * dtd
            self._sparse[key] = SparseQP(self.model, count=len(ids), coupling=coupling)
        return self._sparse[key]
