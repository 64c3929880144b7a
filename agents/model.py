"""Cylindrical Hill-Clohessy-Wiltshire model (paper eq. 1) and its exact ZOH discretization.

State x = [rho, theta, z, rho_dot, theta_dot, z_dot] in (m, rad, m, m/s, rad/s, m/s),
relative to a virtual chief on a circular orbit of radius R and mean motion n.
Input a = [a_rho, a_t, a_z] in m/s^2, a_t the along-track (tangential) acceleration, so the
angular equation reads theta'' + (2 n / R) rho' = a_t / R (the paper's a_F_theta is angular).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

STATE_DIM = 6
INPUT_DIM = 3
RHO, THETA, Z, RHO_DOT, THETA_DOT, Z_DOT = range(STATE_DIM)
IN_PLANE = (RHO, THETA, RHO_DOT, THETA_DOT)  # the part the paper controls
IN_PLANE_INPUTS = (0, 1)  # a_rho, a_t


def continuous_hcw(
    radius_m: float, mean_motion_rad_s: float, radial_stiffness_s2: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Continuous-time (A, B), shapes (6, 6) and (6, 3), of x' = A x + B a.

    ``radial_stiffness_s2``: the coefficient of rho in rho'' (1/s^2); 0 is HCW's 3 n^2.
    Schweighart and Sedwick's J2 model keeps HCW's form with (5 c^2 - 2) n_kep^2 there and the
    frame's rate n c as n (agents/params.py)."""
    r, n = radius_m, mean_motion_rad_s
    a = np.zeros((STATE_DIM, STATE_DIM))
    a[RHO, RHO_DOT] = a[THETA, THETA_DOT] = a[Z, Z_DOT] = 1.0
    a[RHO_DOT, RHO] = radial_stiffness_s2 or 3.0 * n * n
    a[RHO_DOT, THETA_DOT] = 2.0 * r * n
    a[THETA_DOT, RHO_DOT] = -2.0 * n / r
    a[Z_DOT, Z] = -n * n
    b = np.zeros((STATE_DIM, INPUT_DIM))
    b[RHO_DOT, 0] = 1.0
    b[THETA_DOT, 1] = 1.0 / r
    b[Z_DOT, 2] = 1.0
    return a, b


def zoh(a_c: np.ndarray, b_c: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretization via the exponential of the augmented matrix."""
    nx, nu = b_c.shape
    aug = np.zeros((nx + nu, nx + nu))
    aug[:nx, :nx] = a_c
    aug[:nx, nx:] = b_c
    phi = expm(aug * dt_s)
    return phi[:nx, :nx], phi[:nx, nx:]


def discrete_hcw(
    radius_m: float, mean_motion_rad_s: float, dt_s: float, radial_stiffness_s2: float = 0.0
):
    """Discrete (A, B) with x(k+1) = A x(k) + B a(k), a held constant over dt_s."""
    return zoh(*continuous_hcw(radius_m, mean_motion_rad_s, radial_stiffness_s2), dt_s)


def prediction_matrices(a_d: np.ndarray, b_d: np.ndarray, horizon: int):
    """Stacked prediction X = Phi x0 + Gamma U over k = 1..horizon.

    Returns Phi of shape (horizon * nx, nx) and Gamma of shape (horizon * nx, horizon * nu),
    where X stacks x(1)..x(horizon) and U stacks u(0)..u(horizon - 1).
    """
    nx, nu = b_d.shape
    phi = np.zeros((horizon * nx, nx))
    gamma = np.zeros((horizon * nx, horizon * nu))
    power = np.eye(nx)
    blocks = []  # A^j B for j = 0..horizon-1
    for k in range(horizon):
        blocks.append(power @ b_d)
        power = a_d @ power
        phi[k * nx : (k + 1) * nx] = power
    for k in range(horizon):
        for j in range(k + 1):
            gamma[k * nx : (k + 1) * nx, j * nu : (j + 1) * nu] = blocks[k - j]
    return phi, gamma
