"""The local QP against an independent dense statement solved by DAQP, and its fallback."""

from __future__ import annotations

import numpy as np
import pytest

from ringmpc.agents.model import THETA
from ringmpc.agents.qp import LocalQP, ScaledModel, clarabel_settings
from ringmpc.messages.names import QpPath
from tests.qp_oracle import kkt_violation, local_problem, objective, solve_box_qp


@pytest.fixture(scope="module")
def local_qp(params):
    return LocalQP(ScaledModel(params))


def hard_case(rng, k):
    """Initial states from tiny to huge offsets, both signs, so many inputs saturate."""
    scale = 10 ** rng.uniform(-1, 1.5)  # km
    x0 = np.array(
        [
            rng.normal() * scale * 1e3,
            rng.uniform(0, 2 * np.pi),
            rng.normal() * 1e3,
            rng.normal() * scale,
            rng.normal() * scale * 1e-7,
            rng.normal(),
        ]
    )
    theta_offset = (-1) ** k * 10 ** rng.uniform(-4, -0.5)
    return x0, theta_offset


def test_local_qp_matches_daqp_on_hard_random_cases(params, local_qp, rng):
    paths, saturated_both_signs = [], 0
    for k in range(120):
        x0, offset = hard_case(rng, k)
        h, f = local_problem(params, x0, x0[THETA] + offset)
        expected = solve_box_qp(h, f)
        sol = local_qp.solve(x0, offset)
        v = sol.v.ravel()
        paths.append(sol.path)
        assert sol.path != QpPath.FALLBACK, f"case {k}: solver status {sol.status}"
        assert np.max(np.abs(v)) <= 1.0
        j_ours, j_ref = objective(h, f, v), objective(h, f, expected)
        assert j_ours - j_ref <= 1e-6 * max(1.0, abs(j_ref)), f"case {k}: {j_ours} vs {j_ref}"
        assert kkt_violation(h, f, v) < 1e-4, f"case {k}"
        assert np.max(np.abs(v - expected)) < 1e-3, f"case {k}"
        saturated_both_signs += bool(np.any(expected > 0.999) and np.any(expected < -0.999))
    assert paths.count(QpPath.CLARABEL) >= 60, (
        "the hard cases must exercise the interior-point path"
    )
    assert paths.count(QpPath.UNCONSTRAINED) >= 5, "and some must be box-free"
    assert saturated_both_signs >= 20


def test_box_free_solution_equals_the_closed_form(params, local_qp):
    x0 = np.array([150.0, 1.0, 0.0, 0.01, 1e-8, 0.0])
    offset = 2e-4
    h, f = local_problem(params, x0, x0[THETA] + offset)
    sol = local_qp.solve(x0, offset)
    assert sol.path == QpPath.UNCONSTRAINED
    np.testing.assert_allclose(sol.v.ravel(), np.linalg.solve(h, -f), rtol=1e-7, atol=1e-9)


def test_clarabel_alone_agrees_with_the_box_free_path_when_nothing_saturates(params, local_qp):
    x0 = np.array([-80.0, 3.0, 0.0, -0.02, -2e-8, 0.0])
    s0 = local_qp.model.to_scaled(x0)
    fast = local_qp.solve(x0, -1e-4)
    slow = local_qp.solve_clarabel(s0, -1e-4)
    assert fast.path == QpPath.UNCONSTRAINED and slow.path == QpPath.CLARABEL
    np.testing.assert_allclose(slow.v, fast.v, atol=1e-6)


def test_solver_failure_falls_back_to_the_clipped_box_free_minimiser(params):
    settings = clarabel_settings()
    settings.max_iter = 1
    qp = LocalQP(ScaledModel(params), settings)
    x0 = np.array([20e3, 0.0, 0.0, 5.0, 0.0, 0.0])
    sol = qp.solve(x0, 0.2)
    assert sol.path == QpPath.FALLBACK
    assert sol.status != "Solved"
    free = qp.gain @ np.append(qp.model.to_scaled(x0), 0.2)
    np.testing.assert_array_equal(sol.v.ravel(), np.clip(free, -1, 1))


def test_theta_shift_changes_nothing_but_the_angle(params, local_qp):
    """The dynamics do not depend on theta: only the offset to the target matters."""
    x0 = np.array([1e3, 0.5, 0.0, 0.1, 1e-7, 0.0])
    a = local_qp.solve(x0, 0.01).v
    x0[THETA] = 4.0
    b = local_qp.solve(x0, 0.01).v
    np.testing.assert_array_equal(a, b)
