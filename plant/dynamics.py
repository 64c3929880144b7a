"""Two-body motion of all satellites at once (paper eq. 14), thrust held in each RTN frame,
plus any perturbing accelerations (plant/forces.py) added to the right-hand side."""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from ringmpc.plant.spec import IntegratorSettings

DEFAULT_INTEGRATOR = IntegratorSettings()


def two_body_rhs(mu_m3_s2: float, accel_rtn_m_s2: np.ndarray | None, perturb=None, t0_s=0.0):
    """Right-hand side f(t, y) for y = stacked (M, 6) ECI states, thrust fixed in RTN;
    ``perturb(t0_s + t, r, v)`` -> (M, 3) ECI m/s^2 is added when given.

    The RTN directions are written through r and v (along-track = (r^2 v - (r.v) r) / (|h| r))
    so one call costs a few vector operations: the plant's cost is this function (profiled:
    74 calls per step of 355 s at the default tolerances).
    """
    if accel_rtn_m_s2 is None:
        a_r = a_t = a_n = None
    else:
        a_r, a_t, a_n = (np.ascontiguousarray(accel_rtn_m_s2[:, k]) for k in range(3))
        if not np.any(a_n):
            a_n = None

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        s = y.reshape(-1, 6)
        r, v = s[:, :3], s[:, 3:]
        r2 = np.einsum("ij,ij->i", r, r)
        r_norm = np.sqrt(r2)
        coef_r = -mu_m3_s2 / (r2 * r_norm)
        out = np.empty_like(s)
        out[:, :3] = v
        if a_r is None:
            out[:, 3:] = r * coef_r[:, None]
            if perturb is not None:
                out[:, 3:] += perturb(t0_s + t, r, v)
            return out.ravel()
        rv = np.einsum("ij,ij->i", r, v)
        v2 = np.einsum("ij,ij->i", v, v)
        h_norm = np.sqrt(r2 * v2 - rv * rv)
        along = a_t / (h_norm * r_norm)
        coef_r = coef_r + a_r / r_norm - along * rv
        out[:, 3:] = r * coef_r[:, None] + v * (along * r2)[:, None]
        if a_n is not None:
            out[:, 3:] += _cross(r, v) * (a_n / h_norm)[:, None]
        if perturb is not None:
            out[:, 3:] += perturb(t0_s + t, r, v)
        return out.ravel()

    return rhs


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise a x b for (M, 3) arrays, the same products in the same order as np.cross,
    whose axis handling costs ~50 us a call on 35 rows (more than the rest of the RHS)."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def propagate(
    state_eci: np.ndarray,
    dt_s: float,
    mu_m3_s2: float,
    accel_rtn_m_s2: np.ndarray | None = None,
    settings: IntegratorSettings = DEFAULT_INTEGRATOR,
    perturb=None,
    t0_s: float = 0.0,
) -> tuple[np.ndarray, int]:
    """Advance (M, 6) ECI states by dt_s from time t0_s (s since the epoch; only ``perturb``
    reads it). Returns the new states and the RHS evaluation count."""
    if state_eci.shape[0] == 0:
        return state_eci.copy(), 0
    if accel_rtn_m_s2 is not None and not np.any(accel_rtn_m_s2):
        accel_rtn_m_s2 = None
    sol = solve_ivp(
        two_body_rhs(mu_m3_s2, accel_rtn_m_s2, perturb, t0_s),
        (0.0, dt_s),
        state_eci.ravel(),
        method=settings.method,
        rtol=settings.rtol,
        atol=settings.atol,
    )
    if not sol.success:
        raise RuntimeError(f"plant integration failed: {sol.message}")
    return sol.y[:, -1].reshape(-1, 6), int(sol.nfev)
