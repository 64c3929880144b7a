"""The discrete cylindrical HCW model against direct integration of the continuous one."""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from ringmpc.agents.model import continuous_hcw, discrete_hcw, prediction_matrices


def test_zoh_matches_integrating_the_continuous_model_with_held_input(params, rng):
    a_c, b_c = continuous_hcw(params.radius_m, params.mean_motion_rad_s)
    a_d, b_d = discrete_hcw(params.radius_m, params.mean_motion_rad_s, params.dt_s)
    for _ in range(5):
        x0 = rng.normal(size=6) * [2e3, 0.1, 1e3, 1.0, 1e-5, 1.0]
        u = rng.uniform(-1e-3, 1e-3, size=3)
        sol = solve_ivp(
            lambda _t, x, u=u: a_c @ x + b_c @ u,
            (0.0, params.dt_s),
            x0,
            method="DOP853",
            rtol=1e-12,
            atol=1e-12,
        )
        expected = sol.y[:, -1]
        got = a_d @ x0 + b_d @ u
        np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-9)


def test_model_equations_follow_the_paper_with_tangential_acceleration(params):
    a_c, b_c = continuous_hcw(params.radius_m, params.mean_motion_rad_s)
    n, r = params.mean_motion_rad_s, params.radius_m
    x = np.array([100.0, 0.2, 50.0, 0.3, 2e-6, -0.1])
    u = np.array([1e-4, 2e-4, 3e-4])
    dx = a_c @ x + b_c @ u
    assert np.isclose(dx[3], 3 * n**2 * x[0] + 2 * r * n * x[4] + u[0])
    assert np.isclose(dx[4], -2 * n / r * x[3] + u[1] / r)
    assert np.isclose(dx[5], -(n**2) * x[2] + u[2])


def test_prediction_matrices_equal_stepping_the_model(params, rng):
    a_d, b_d = discrete_hcw(params.radius_m, params.mean_motion_rad_s, params.dt_s)
    horizon = 7
    phi, gamma = prediction_matrices(a_d, b_d, horizon)
    x0 = rng.normal(size=6)
    u = rng.normal(size=(horizon, 3)) * 1e-4
    x, stacked = x0, []
    for k in range(horizon):
        x = a_d @ x + b_d @ u[k]
        stacked.append(x)
    np.testing.assert_allclose(phi @ x0 + gamma @ u.ravel(), np.concatenate(stacked), rtol=1e-12)
