"""An independent statement of the paper's QP: dense, in SI, built by stepping the model.

It shares nothing with agents.qp but the discrete (A, B) (tested on its own against direct
integration), so agreement with it checks the scaling, the condensation and the solvers.
"""

from __future__ import annotations

import daqp
import numpy as np

from ringmpc.agents.model import discrete_hcw


def response(params, x0, horizon=None):
    """(free response (Np, 6), input response (Np, 6, 2 Np)) per unit v (fraction of u_max)."""
    np_ = horizon or params.horizon
    p = params
    a, b = discrete_hcw(p.radius_m, p.mean_motion_rad_s, p.dt_s, p.radial_stiffness_s2)
    b_in = b[:, :2] * params.u_max_m_s2
    free = np.zeros((np_, 6))
    forced = np.zeros((np_, 6, 2 * np_))
    x = np.array(x0, dtype=float)
    for k in range(np_):
        x = a @ x
        free[k] = x
    for j in range(2 * np_):
        step, comp = divmod(j, 2)
        x = np.zeros(6)
        for k in range(np_):
            x = a @ x + (b_in[:, comp] if k == step else 0.0)
            forced[k, :, j] = x
    return free, forced


def local_problem(params, x0, theta_bar_abs):
    """H, f with J(v) = 0.5 v'Hv + f'v + const for one satellite (no theta term if None)."""
    free, forced = response(params, x0)
    np_ = params.horizon
    km = params.rho_scale_m
    w_u = np.full(2 * np_, params.alpha_u * params.input_weight_scale**2)
    w_u[: 2 * params.input_cost_from_step] = 0.0  # eq. 11 read literally: u(0) not weighed
    h = 2.0 * np.diag(w_u)
    f = np.zeros(2 * np_)
    for k in range(np_):
        w = params.alpha_rho * (params.alpha_end if k == np_ - 1 else 1.0)
        g = forced[k, 0] / km
        h += 2.0 * w * np.outer(g, g)
        f += 2.0 * w * g * free[k, 0] / km
    if theta_bar_abs is None:
        return h, f
    w_t = params.alpha_end * params.alpha_theta
    g = forced[-1, 1]
    h += 2.0 * w_t * np.outer(g, g)
    f += 2.0 * w_t * g * (free[-1, 1] - theta_bar_abs)
    return h, f


def ring_neighbors(thetas, p):
    """By ring order: {i: [(j, angle of j made consistent with i's side of the ring)]}."""
    order = list(np.argsort(thetas))
    m = len(thetas)
    out = {}
    for pos, i in enumerate(order):
        chosen = []
        for step in range(1, p // 2 + 1):
            j = order[(pos + step) % m]
            chosen.append((j, thetas[i] + (thetas[j] - thetas[i]) % (2 * np.pi)))
            j = order[(pos - step) % m]
            chosen.append((j, thetas[i] - (thetas[i] - thetas[j]) % (2 * np.pi)))
        out[i] = chosen
    return out


def central_problem(params, x0s, p):
    """H, f of CentMPC (paper eq. 11) for states x0s (M, 6): theta_bar from decision variables."""
    m, nv = len(x0s), 2 * params.horizon
    h = np.zeros((m * nv, m * nv))
    f = np.zeros(m * nv)
    g_rows = np.zeros((m, m * nv))
    e = np.zeros(m)
    for i, x0 in enumerate(x0s):
        hi, fi = local_problem(params, x0, None)
        h[i * nv : (i + 1) * nv, i * nv : (i + 1) * nv] = hi
        f[i * nv : (i + 1) * nv] = fi
        free, forced = response(params, x0)
        g_rows[i, i * nv : (i + 1) * nv] = forced[-1, 1]
        e[i] = free[-1, 1]  # terminal angle with no input, absolute
    d = np.eye(m)
    b = np.zeros(m)
    for i, chosen in ring_neighbors(x0s[:, 1], p).items():
        for j, consistent in chosen:
            d[i, j] -= 1.0 / len(chosen)
            b[i] += (consistent - x0s[j, 1]) / len(chosen)
    w = params.alpha_end * params.alpha_theta
    dg = d @ g_rows
    h += 2.0 * w * dg.T @ dg
    f += 2.0 * w * dg.T @ (d @ e - b)
    return h, f


def solve_box_qp(h, f):
    """DAQP, dense active set, on min 0.5 v'Hv + f'v s.t. -1 <= v <= 1."""
    n = len(f)
    sense = np.zeros(n, dtype=np.intc)
    v, _fval, flag, _info = daqp.solve(h, f, np.zeros((0, n)), np.ones(n), -np.ones(n), sense)
    assert flag == 1, f"DAQP failed with exit flag {flag}"
    return np.asarray(v)


def objective(h, f, v):
    return 0.5 * v @ h @ v + f @ v


def kkt_violation(h, f, v, tol=1e-6):
    """Largest violation of the box-QP optimality conditions at v (scaled gradient units)."""
    g = h @ v + f
    at_upper, at_lower = v >= 1 - tol, v <= -1 + tol
    free = ~(at_upper | at_lower)
    worst = np.max(np.abs(g[free]), initial=0.0)
    worst = max(worst, np.max(g[at_upper], initial=0.0), np.max(-g[at_lower], initial=0.0))
    return worst / max(1.0, np.max(np.abs(f)))
