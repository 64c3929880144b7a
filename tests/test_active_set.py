"""The bound-set shortcut of dmpc-coop's local updates (agents/active_set.py) against DAQP, an
independent active-set solver (tests/qp_oracle.py): exact when the bounds it keeps are the
optimum's, and never an answer when they are not."""

from __future__ import annotations

import numpy as np
import pytest

from ringmpc.agents.active_set import BoundSetShortcut
from ringmpc.agents.cooperative import CoopAgent
from ringmpc.agents.qp import ScaledModel
from tests.qp_oracle import solve_box_qp


@pytest.fixture
def family(params):
    """dmpc-coop's own QP family: the paper's H0 and terminal-angle gradient g."""
    m = ScaledModel(params)
    return m.h0, m.g_theta, 2.0 * m.w_theta


def saturating_q(h0, g, rng, scale):
    return scale * rng.standard_normal(h0.shape[0]) * np.sqrt(np.diag(h0))


def bounds_of(v):
    return np.round(v) * (np.abs(v) > 1 - 1e-9)


@pytest.mark.parametrize("seed", range(4))
def test_with_the_optimums_bounds_kept_it_is_the_optimum(family, seed):
    h0, g, alpha = family
    rng = np.random.default_rng(seed)
    shortcut = BoundSetShortcut(h0, g, alpha)
    h = h0 + alpha * np.outer(g, g)
    q = saturating_q(h0, g, rng, 0.05)
    first = solve_box_qp(h, q)
    assert 0 < np.sum(np.abs(first) > 1 - 1e-9) < q.size, "some bounds bind, not all"
    shortcut.remember(first)
    hits = 0
    for c in np.linspace(-1.0, 1.0, 21) * 1e-3 * np.abs(q).max():
        q_now = q + c * g  # what changes from one exchange to the next: the g term
        expected = solve_box_qp(h, q_now)
        got = shortcut.solve(q_now)
        if got is not None:
            hits += 1
            np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)
        else:  # only when the optimum's bounds differ from the kept ones
            assert not np.array_equal(bounds_of(expected), bounds_of(first))
    assert hits >= 10


def amended(family, seed):
    """Bounds of another problem's optimum kept: what one try and what 30 give, and DAQP's."""
    h0, g, alpha = family
    rng = np.random.default_rng(100 + seed)
    h = h0 + alpha * np.outer(g, g)
    q, other = (saturating_q(h0, g, rng, 0.05) for _ in range(2))
    kept, expected = solve_box_qp(h, other), solve_box_qp(h, q)
    assert not np.array_equal(bounds_of(kept), bounds_of(expected))
    results = []
    for tries in (1, 30):
        shortcut = BoundSetShortcut(h0, g, alpha, tries=tries)
        shortcut.remember(kept)
        results.append(shortcut.solve(q))
    return *results, expected


def test_from_other_bounds_it_amends_them_to_the_optimum_or_gives_no_answer(family):
    """Kept bounds that are not the optimum's are never taken as they are (one try: no
    answer); the primal-dual active-set steps end at DAQP's optimum or give up, and here
    they do find it at least once."""
    found = 0
    for seed in range(4):
        once, amended_30, expected = amended(family, seed)
        assert once is None
        if amended_30 is not None:
            np.testing.assert_allclose(amended_30, expected, rtol=0, atol=1e-9)
            found += 1
    assert found > 0


def test_the_local_update_takes_the_shortcut_only_when_it_is_clarabels_answer(params):
    """Saturated rounds of one agent alone (no neighbors: its term is w t^2): the rounds after
    the first keep Clarabel's bounds and give Clarabel's answer."""
    agent = CoopAgent(0, params, 2)
    x0 = np.zeros(6)
    x0[0], x0[3] = 4000.0, 0.5  # far off: the thrust box binds
    agent.begin(x0, {})
    assert agent.step.path == "clarabel"
    first = agent.step.v.copy()
    for _ in range(3):
        agent.absorb({})
        agent.update()
        assert agent.step.path == "bound-set"
        np.testing.assert_allclose(agent.step.v, first, rtol=0, atol=1e-6)
