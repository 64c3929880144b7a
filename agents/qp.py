"""One satellite's MPC quadratic program (paper eqs. 4-10, 12-13), built once, updated per step.

Decision variables are the in-plane inputs over the horizon as fractions of u_max,
v = [v_rho(0), v_t(0), ..., v_rho(Np-1), v_t(Np-1)], each in [-1, 1] (the thrust box).
The cost, in the weight units of :class:`agents.params.MpcParams`, is

    sum_{k=1}^{Np-1} alpha_rho rho_k^2 + sum_{k=k0}^{Np-1} alpha_u s^2 |v_k|^2
    + alpha_end (alpha_theta (theta_Np - theta_bar)^2 + alpha_rho rho_Np^2),

(k0 = 0 and s = 1 by default; params.input_cost_from_step and input_weight_scale give the
paper's other readings), with theta measured from the satellite's own current angle (the
dynamics do not depend on theta, so the shift is exact and keeps the numbers small).

Two exact paths solve it:

* the box-free minimiser, pre-factored once (a 128 x 5 gain applied to the state): for a
  convex QP, if it lies inside the box it *is* the constrained optimum;
* otherwise Clarabel on the sparse (states kept) formulation in scaled units, built once and
  updated with ``solver.update(q=..., b=...)``. Its status is checked on every solve; on any
  failure the clipped box-free minimiser is returned and the failure is counted.

All scaling lives here: lengths by ``rho_scale_m``, rates by the mean motion, inputs by u_max.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import clarabel
import numpy as np
import scipy.linalg as la
import scipy.sparse as sp

from ringmpc.agents.model import IN_PLANE, IN_PLANE_INPUTS, discrete_hcw, prediction_matrices
from ringmpc.agents.params import MpcParams
from ringmpc.messages.names import QpPath

NS = 4  # in-plane scaled state: rho, theta, rho_dot, theta_dot
NV = 2  # in-plane inputs: v_rho, v_t
S_RHO, S_THETA = 0, 1
BOX_TOL = 1e-9  # a box-free minimiser this far outside the box still goes to Clarabel
CLARABEL_BOX_TOL = 1e-6  # an interior-point answer may sit this far outside; it is clipped


@dataclass(frozen=True)
class QpSolution:
    """Inputs over the horizon, shape (Np, 2), as fractions of u_max, and how they were found."""

    v: np.ndarray
    path: str  # a QpPath
    status: str  # solver status text ("box-free" for the unconstrained path)
    iterations: int


class ScaledModel:
    """In-plane model in scaled units and its condensed prediction, shared by all QPs."""

    def __init__(self, params: MpcParams):
        self.params = params
        n, length = params.mean_motion_rad_s, params.rho_scale_m
        a6, b6 = discrete_hcw(params.radius_m, n, params.dt_s, params.radial_stiffness_s2)
        idx = np.array(IN_PLANE)
        a4, b4 = a6[np.ix_(idx, idx)], b6[np.ix_(idx, np.array(IN_PLANE_INPUTS))]
        self.scale = np.array([length, 1.0, length * n, n])  # SI = scale * scaled
        self.a = a4 * self.scale[None, :] / self.scale[:, None]
        self.b = b4 * params.u_max_m_s2 / self.scale[:, None]
        np_ = params.horizon
        phi, gamma = prediction_matrices(self.a, self.b, np_)
        self.phi_rho, self.gamma_rho = phi[S_RHO::NS], gamma[S_RHO::NS]  # (Np, 4), (Np, 2Np)
        self.phi_theta_end, self.g_theta = phi[-NS + S_THETA], gamma[-NS + S_THETA]
        w_rho = np.full(np_, params.alpha_rho)
        w_rho[-1] *= params.alpha_end
        self.w_rho = w_rho
        self.w_theta = params.alpha_end * params.alpha_theta
        # Hessian and linear-term map without the terminal theta term (CentMPC couples it).
        wg = self.gamma_rho * w_rho[:, None]
        # The input weight per decision variable: alpha_u in its unit (input_weight_scale is
        # u_max in that unit), none on u(0) when the cost is read from k = 1.
        w_u = np.full(NV * np_, params.alpha_u * params.input_weight_scale**2)
        w_u[: NV * params.input_cost_from_step] = 0.0
        self.w_u = w_u
        self.h0 = 2.0 * (np.diag(w_u) + self.gamma_rho.T @ wg)
        self.q0_x = 2.0 * wg.T @ self.phi_rho  # q = q0_x @ s0 (+ theta terms)
        self._shared: dict = {}

    def shared(self, key, build):
        """``build()``, once per key for every QP of this model: read-only data that the
        agents of one process share (a pre-factored gain, Clarabel's matrices, ...)."""
        if key not in self._shared:
            self._shared[key] = build()
        return self._shared[key]

    def to_scaled(self, x0: np.ndarray) -> np.ndarray:
        """SI 6-state -> scaled in-plane state with theta measured from itself (so 0)."""
        s = x0[list(IN_PLANE)] / self.scale
        s[S_THETA] = 0.0
        return s

    def to_scaled_many(self, x0s: np.ndarray) -> np.ndarray:
        """Rows of SI 6-states, shape (M, 6) -> (M, 4) scaled, theta zeroed."""
        s = x0s[:, list(IN_PLANE)] / self.scale
        s[:, S_THETA] = 0.0
        return s


MODELS_KEPT = 8  # parameter sets a process keeps models for (a sweep's in-process runs)


@functools.lru_cache(maxsize=MODELS_KEPT)
def scaled_model(params: MpcParams) -> ScaledModel:
    """The read-only QP data for ``params``, built once per process and parameter set: the
    agents of one process share it, and a node forked from the warm server inherits the one
    the server built for its swarm (orchestrator/swarm/warm.py). ``cache_info().misses``
    counts the builds."""
    return ScaledModel(params)


class LocalQP:
    """The per-satellite QP of FD-MPC and DMPC-IS."""

    def __init__(self, model: ScaledModel, settings: clarabel.DefaultSettings | None = None):
        self.model = model
        self.nv = NV * model.params.horizon
        # q(s0, theta_bar) = q_x @ s0 + q_t * theta_bar; box-free minimiser gain @ [s0, theta_bar]
        self.hessian, self.q_x, self.q_t, self.gain = model.shared("local", lambda: _local(model))
        self._sparse = SparseQP(model, settings)

    def linear_term(self, s0: np.ndarray, theta_bar_rel: float) -> np.ndarray:
        return self.q_x @ s0 + self.q_t * theta_bar_rel

    def solve(self, x0: np.ndarray, theta_bar_rel: float) -> QpSolution:
        """Solve for SI state x0 (6,) and terminal target theta_bar_rel (rad, own-relative)."""
        s0 = self.model.to_scaled(x0)
        v_free = self.gain @ np.append(s0, theta_bar_rel)
        if np.max(np.abs(v_free)) <= 1.0 + BOX_TOL:
            return QpSolution(v_free.reshape(-1, NV), QpPath.UNCONSTRAINED, "box-free", 0)
        return self.solve_clarabel(s0, theta_bar_rel, fallback=v_free)

    def solve_clarabel(self, s0, theta_bar_rel, fallback=None) -> QpSolution:
        """The Clarabel path alone (benchmarks and tests call it directly)."""
        if fallback is None:
            fallback = self.gain @ np.append(s0, theta_bar_rel)
        q_terminal = -2.0 * self.model.w_theta * theta_bar_rel
        v, status, iters = self._sparse.solve(s0, {self._sparse.theta_end_offset: q_terminal})
        if v is None:
            return QpSolution(
                np.clip(fallback, -1.0, 1.0).reshape(-1, NV), QpPath.FALLBACK, status, iters
            )
        return QpSolution(v.reshape(-1, NV), QpPath.CLARABEL, status, iters)


def _local(m: ScaledModel):
    """The local QP's Hessian, linear-term maps and box-free gain."""
    hess = m.h0 + 2.0 * m.w_theta * np.outer(m.g_theta, m.g_theta)
    q_x = m.q0_x + 2.0 * m.w_theta * np.outer(m.g_theta, m.phi_theta_end)
    q_t = -2.0 * m.w_theta * m.g_theta
    chol = la.cho_factor(hess)
    return hess, q_x, q_t, -la.cho_solve(chol, np.column_stack([q_x, q_t]))


def clarabel_settings() -> clarabel.DefaultSettings:
    s = clarabel.DefaultSettings()
    s.verbose = False
    s.presolve_enable = False  # keeps data updates always allowed
    s.max_iter = 200
    # Measured on the local QP: refinement doubled the solve time (3.5 -> 1.6 ms median)
    # with no loss of accuracy against DAQP (objective within 1e-8 relative on 200 cases).
    s.iterative_refinement_enable = False
    # Default gaps (1e-8) left inputs 1e-2 off an active bound; 1e-10 gives 2e-4 at the same
    # cost (1.5 ms median on 120 hard cases, against DAQP).
    s.tol_gap_abs = s.tol_gap_rel = s.tol_feas = 1e-10
    s.tol_ktratio = 1e-8
    return s


class SparseQP:
    """Clarabel on the sparse formulation of one or several decoupled-dynamics satellites.

    theta is a pure integrator that only its terminal value is penalised for, so it is not
    kept per step: per satellite the variables are v (2 Np), r(1..Np) = [rho, rho_dot,
    theta_dot] (3 Np) and theta(Np) (1). Equality rows r(k+1) - A r(k) - B v(k) = 0 and one
    row theta(Np) = sum_k (a_theta r(k) + b_theta v(k)) (b carries the k = 0 terms), then the
    box. (Measured: a quarter fewer KKT rows than keeping theta per step, same answers.)
    ``coupling`` is an optional (M, M) matrix added to P on the terminal-theta variables.

    One satellite's matrices are built once per model and shared (ScaledModel.shared); the
    Clarabel solver, which holds each QP's own iterates, is made at its first solve.
    """

    R = (0, 2, 3)  # rho, rho_dot, theta_dot in the scaled state

    def __init__(self, model: ScaledModel, settings=None, count: int = 1, coupling=None):
        np_ = model.params.horizon
        self.count, self.np_ = count, np_
        nv, nr = NV * np_, len(self.R) * np_
        self.block = nv + nr + 1
        self.theta_end_offset = nv + nr  # index of theta(Np) in a block
        r = list(self.R)
        self.a_r, self.b_r = model.a[np.ix_(r, r)], model.b[r]
        self.a_theta, self.b_theta = model.a[S_THETA, r], model.b[S_THETA]
        if count == 1:
            key = ("sparse", None if coupling is None else np.asarray(coupling).tobytes())
            data = model.shared(key, lambda: self._matrices(model, coupling))
        else:  # CentMPC's joint QP: one per neighbor graph, not kept
            data = self._matrices(model, coupling)
        self.p_upper, self.a_mat, self.b, self.rows, self.eq_rows = data
        self.q = np.zeros(self.block * count)
        self.cones = []
        for _ in range(count):
            self.cones += [clarabel.ZeroConeT(nr + 1), clarabel.NonnegativeConeT(2 * nv)]
        self.settings = settings
        self._solver: clarabel.DefaultSolver | None = None

    @property
    def solver(self) -> clarabel.DefaultSolver:
        if self._solver is None:
            self._solver = clarabel.DefaultSolver(
                self.p_upper, self.q, self.a_mat, self.b, self.cones,
                self.settings or clarabel_settings(),
            )  # fmt: skip
        return self._solver

    def _matrices(self, m: ScaledModel, coupling):
        """P's upper triangle, A, b and the row counts (read-only once built)."""
        count, nv, nr = self.count, NV * self.np_, len(self.R) * self.np_
        p_diag = np.zeros(self.block)
        p_diag[:nv] = 2.0 * m.w_u
        p_diag[nv : nv + nr : len(self.R)] = 2.0 * m.w_rho  # rho is r[0]
        if coupling is None:
            p_diag[self.theta_end_offset] = 2.0 * m.w_theta
        p = sp.kron(sp.eye(count), sp.diags(p_diag), format="csc")
        if coupling is not None:
            idx = self.theta_end_offset + self.block * np.arange(count)
            c = sp.coo_matrix(coupling)
            p = p + sp.csc_matrix((c.data, (idx[c.row], idx[c.col])), shape=p.shape)
        eq = self._dynamics_rows()
        box = sp.hstack([sp.eye(nv), sp.csc_matrix((nv, nr + 1))])
        one = sp.vstack([eq, box, -box])
        a_mat = sp.kron(sp.eye(count), one, format="csc")
        b = np.tile(np.concatenate([np.zeros(nr + 1), np.ones(2 * nv)]), count)
        return sp.triu(p, format="csc"), a_mat, b, one.shape[0], eq.shape[0]

    def _dynamics_rows(self):
        np_, nr = self.np_, len(self.R)
        shift = sp.diags([1.0], [-1], shape=(np_, np_))
        states = sp.eye(nr * np_) - sp.kron(shift, sp.csc_matrix(self.a_r))
        inputs = -sp.kron(sp.eye(np_), sp.csc_matrix(self.b_r))
        dynamics = sp.hstack([inputs, states, sp.csc_matrix((nr * np_, 1))])
        # theta(Np) - sum_{k=1}^{Np-1} a_theta r(k) - sum_{k=0}^{Np-1} b_theta v(k) = a_theta r(0)
        r_terms = np.concatenate([np.tile(-self.a_theta, np_ - 1), np.zeros(nr)])
        theta_row = np.concatenate([np.tile(-self.b_theta, np_), r_terms, [1.0]])
        return sp.vstack([dynamics, sp.csc_matrix(theta_row)]).tocsc()

    def solve(self, s0s: np.ndarray, q_entries: dict[int, float]):
        """s0s: scaled initial states, shape (4,) or (M, 4); q_entries: {variable index: value}.

        Returns (v stacked over satellites or None on failure, status text, iterations).
        """
        r0 = np.atleast_2d(s0s)[:, list(self.R)]  # theta(0) is 0: own-relative
        b = self.b.copy()
        starts = self.rows * np.arange(self.count)
        b[starts[:, None] + np.arange(len(self.R))] = r0 @ self.a_r.T
        b[starts + self.eq_rows - 1] = r0 @ self.a_theta
        q = np.zeros_like(self.q)
        for index, value in q_entries.items():
            q[index] = value
        self.solver.update(q=q, b=b)
        sol = self.solver.solve()
        status = str(sol.status).split(".")[-1]
        nv = NV * self.np_
        z = np.asarray(sol.x)
        v = z.reshape(self.count, self.block)[:, :nv].ravel() if z.size else z
        ok = (
            sol.status == clarabel.SolverStatus.Solved
            and v.size == nv * self.count
            and np.all(np.isfinite(v))
            and np.max(np.abs(v)) <= 1.0 + CLARABEL_BOX_TOL
        )
        if not ok:
            return None, status, int(sol.iterations)
        return np.clip(v, -1.0, 1.0), status, int(sol.iterations)
