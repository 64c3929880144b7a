"""Near-circular orbital elements, vectorized: ECI state <-> [a, ex, ey, i, node, lambda].

a in m; (ex, ey) the eccentricity vector in the node frame (ex along the ascending node);
i, node and lambda = omega + M (the mean argument of latitude) in rad. Unlike the classical
elements they stay defined at e = 0, where mean guidance lives (plant/mean_states.py).
"""

from __future__ import annotations

import numpy as np

KEPLER_ITERATIONS = 8  # Newton's, from E = M: e < 0.01 converges to rounding in three


def osculating_elements(x: np.ndarray, mu_m3_s2: float) -> tuple[np.ndarray, np.ndarray]:
    """(..., 6) ECI states -> ((..., 6) elements, (...) the osculating argument of latitude
    u in rad)."""
    r, v = x[..., :3], x[..., 3:]
    rn = np.linalg.norm(r, axis=-1)
    v2 = np.einsum("...j,...j->...", v, v)
    a = 1.0 / (2.0 / rn - v2 / mu_m3_s2)
    h = np.cross(r, v)
    hn = np.linalg.norm(h, axis=-1)
    inc = np.arccos(np.clip(h[..., 2] / hn, -1.0, 1.0))
    node = np.arctan2(h[..., 0], -h[..., 1])
    evec = np.cross(v, h) / mu_m3_s2 - r / rn[..., None]
    n_hat = np.stack([np.cos(node), np.sin(node), np.zeros_like(node)], axis=-1)
    m_hat = np.cross(h / hn[..., None], n_hat)  # in the plane, 90 deg ahead of the node
    ex = np.einsum("...j,...j->...", evec, n_hat)
    ey = np.einsum("...j,...j->...", evec, m_hat)
    u = np.arctan2(np.einsum("...j,...j->...", r, m_hat), np.einsum("...j,...j->...", r, n_hat))
    e, omega = np.hypot(ex, ey), np.arctan2(ey, ex)
    f = u - omega
    big_e = 2.0 * np.arctan2(np.sqrt(1 - e) * np.sin(f / 2), np.sqrt(1 + e) * np.cos(f / 2))
    lam = omega + big_e - e * np.sin(big_e)
    return np.stack([a, ex, ey, inc, node, lam], axis=-1), u


def keplerian_eci(el: np.ndarray, mu_m3_s2: float) -> np.ndarray:
    """(M, 6) elements -> (M, 6) the ECI states of the Keplerian orbits they describe."""
    a, ex, ey, inc, node, lam = el.T
    e, omega = np.hypot(ex, ey), np.arctan2(ey, ex)
    m = lam - omega
    big_e = m.copy()
    for _ in range(KEPLER_ITERATIONS):
        big_e = big_e - (big_e - e * np.sin(big_e) - m) / (1 - e * np.cos(big_e))
    f = 2.0 * np.arctan2(np.sqrt(1 + e) * np.sin(big_e / 2), np.sqrt(1 - e) * np.cos(big_e / 2))
    p = a * (1 - e * e)
    rn = p / (1 + e * np.cos(f))
    co, so, ci, si = np.cos(node), np.sin(node), np.cos(inc), np.sin(inc)
    cu, su = np.cos(omega + f)[:, None], np.sin(omega + f)[:, None]
    n_hat = np.stack([co, so, np.zeros_like(co)], axis=-1)
    m_hat = np.stack([-so * ci, co * ci, si], axis=-1)
    r_hat, t_hat = cu * n_hat + su * m_hat, -su * n_hat + cu * m_hat
    speed = np.sqrt(mu_m3_s2 / p)
    v = (speed * e * np.sin(f))[:, None] * r_hat + (speed * (1 + e * np.cos(f)))[:, None] * t_hat
    return np.hstack([rn[:, None] * r_hat, v])
