"""CentMPC's joint QP against the independent dense statement solved by DAQP."""

from __future__ import annotations

import numpy as np
import pytest

from ringmpc.agents.central import CentralController
from ringmpc.messages.names import QpPath
from tests.qp_oracle import central_problem, kkt_violation, objective, solve_box_qp


def ring_states(thetas, rho_m=0.0, rho_dot=0.0):
    x = np.zeros((len(thetas), 6))
    x[:, 0], x[:, 1], x[:, 3] = rho_m, thetas, rho_dot
    return x


@pytest.mark.parametrize(
    ("thetas", "p", "expected_path"),
    [
        # a nearly even ring: small corrections, no input saturates
        ([0.01, 1.05, 2.09, 3.15, 4.18, 5.24], 2, QpPath.UNCONSTRAINED),
        # a ring with a wide gap across 2 pi: saturating manoeuvres
        ([0.3, 0.9, 1.5, 2.1, 2.7, 3.3], 2, QpPath.CLARABEL),
        ([0.3, 0.9, 1.5, 2.1, 2.7, 3.3, 3.9], 4, QpPath.CLARABEL),
    ],
)
def test_central_qp_matches_daqp_on_the_joint_problem(params, thetas, p, expected_path):
    x0s = ring_states(np.array(thetas), rho_m=np.linspace(-300, 300, len(thetas)))
    ctrl = CentralController(params, p)
    decisions = ctrl.decide_all({i: x for i, x in enumerate(x0s)})
    v = np.concatenate([decisions[i].qp.v.ravel() for i in range(len(thetas))])
    assert {d.qp.path for d in decisions.values()} == {expected_path}
    h, f = central_problem(params, x0s, p)
    expected = solve_box_qp(h, f)
    j_ours, j_ref = objective(h, f, v), objective(h, f, expected)
    assert j_ours - j_ref <= 1e-9 * max(1.0, abs(j_ref))
    assert kkt_violation(h, f, v) < 1e-4
    # Inputs sitting on a bound with a multiplier ~1e-5 are nearly free: allow 1e-2 there.
    np.testing.assert_allclose(v, expected, atol=1e-2)


def test_central_setpoints_are_the_mean_of_the_current_neighbor_angles(params):
    thetas = np.array([0.1, 1.0, 2.5, 4.0, 6.0])
    ctrl = CentralController(params, 2)
    decisions = ctrl.decide_all({i: x for i, x in enumerate(ring_states(thetas))})
    # satellite 0's neighbors are 4 (behind, across 2 pi) and 1 (ahead)
    assert set(decisions[0].neighbors.ids) == {1, 4}
    assert np.isclose(decisions[0].setpoint_theta_rad, 0.5 * (1.0 + 6.0 - 2 * np.pi))
