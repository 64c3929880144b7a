"""dmpc-coop's distributed solve against CentMPC's joint QP (agents/central.py) and against the
independent dense statement solved by DAQP (tests/qp_oracle.py)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ringmpc.agents.central import CentralController
from ringmpc.agents.cooperative import CoopAgent, numpy_sum, solve_together
from ringmpc.agents.params import CoopSettings
from ringmpc.messages.names import PATH_CODES, QpPath
from ringmpc.orchestrator.scenario import Scenario, build
from ringmpc.orchestrator.sim.runner import run_in_process
from tests.qp_oracle import central_problem, kkt_violation, objective, solve_box_qp

TIGHT = CoopSettings(iterations=20_000, tolerance=1e-13)


@pytest.fixture
def short(params):
    """The paper's model with a 16-step horizon: Clarabel's per-exchange solves stay cheap
    enough to iterate to the optimum in a test (the algorithm does not depend on Np)."""
    return dataclasses.replace(params, horizon=16)


def ring_states(thetas, rho_m=0.0, rho_dot=0.0):
    x = np.zeros((len(thetas), 6))
    x[:, 0], x[:, 1], x[:, 3] = rho_m, thetas, rho_dot
    return x


def together(params, p, x0s, settings=TIGHT):
    agents = {i: CoopAgent(i, params, p, settings) for i in range(len(x0s))}
    return solve_together(agents, {i: x for i, x in enumerate(x0s)}), agents


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("p", [2, 4])
def test_box_free_inputs_equal_centmpcs_on_random_rings(short, seed, p):
    params = short
    rng = np.random.default_rng(seed)
    m = int(rng.integers(p + 2, 10))
    even = np.linspace(0.0, 2 * np.pi, m, endpoint=False)
    thetas = np.remainder(even + rng.normal(0.0, 4e-4, m) + rng.uniform(0, 2 * np.pi), 2 * np.pi)
    x0s = ring_states(thetas, rho_m=rng.normal(0.0, 2.0, m), rho_dot=rng.normal(0.0, 1e-4, m))
    expected = CentralController(params, p).decide_all({i: x for i, x in enumerate(x0s)})
    got, agents = together(params, p, x0s)
    assert {d.qp.path for d in expected.values()} == {QpPath.UNCONSTRAINED}
    for i in range(m):
        np.testing.assert_allclose(got[i].qp.v, expected[i].qp.v, rtol=0, atol=1e-6)
        np.testing.assert_allclose(got[i].accel_rtn_m_s2, expected[i].accel_rtn_m_s2, atol=1e-9)
        assert got[i].setpoint_theta_rad == pytest.approx(expected[i].setpoint_theta_rad)
        assert got[i].neighbors == expected[i].neighbors
    assert all(a.step.finish for a in agents.values()), "stopped by the tolerance, not K"


@pytest.mark.parametrize(
    ("thetas", "p"),
    [([0.3, 0.9, 1.5, 2.1, 2.7, 3.3], 2), ([0.3, 0.9, 1.5, 2.1, 2.7, 3.3, 3.9], 4)],
)
def test_with_saturated_inputs_it_reaches_the_joint_optimum_daqp_finds(short, thetas, p):
    params = short
    x0s = ring_states(np.array(thetas), rho_m=np.linspace(-300, 300, len(thetas)))
    got, _ = together(params, p, x0s, CoopSettings(iterations=20_000, tolerance=1e-10))
    saturated = {QpPath.CLARABEL, QpPath.BOUND_SET}  # the last update: Clarabel's bounds kept
    assert {d.qp.path for d in got.values()} & saturated
    v = np.concatenate([got[i].qp.v.ravel() for i in range(len(thetas))])
    h, f = central_problem(params, x0s, p)
    expected = solve_box_qp(h, f)
    j_ours, j_ref = objective(h, f, v), objective(h, f, expected)
    assert j_ours - j_ref <= 1e-9 * max(1.0, abs(j_ref))
    assert kkt_violation(h, f, v) < 1e-8
    np.testing.assert_allclose(v, expected, rtol=0, atol=1e-6)
    central = CentralController(params, p).decide_all({i: x for i, x in enumerate(x0s)})
    v_central = np.concatenate([central[i].qp.v.ravel() for i in range(len(thetas))])
    assert j_ours <= objective(h, f, v_central) + 1e-9 * abs(j_ref)


def test_a_few_iterations_are_not_the_optimum_and_more_get_closer(short):
    params = short
    thetas = np.array([0.3, 1.2, 2.0, 3.3, 4.1, 5.3])
    x0s = ring_states(thetas)
    h, f = central_problem(params, x0s, 2)
    best = objective(h, f, solve_box_qp(h, f))
    gaps = []
    for k in (2, 20, 200):
        got, agents = together(params, 2, x0s, CoopSettings(iterations=k, tolerance=1e-13))
        assert all(a.step.rounds == k for a in agents.values())
        v = np.concatenate([got[i].qp.v.ravel() for i in range(len(thetas))])
        gaps.append(objective(h, f, v) - best)
    assert gaps[0] > gaps[1] > gaps[2] >= -1e-9 * abs(best)


def test_the_tolerance_ends_a_step_only_after_the_floor_of_exchanges(short):
    """With a tolerance loose enough to end a step after its first exchanges, the floor
    ``min_iterations`` holds every agent to it, and then the tolerance still ends the step
    before ``iterations``."""
    x0s = ring_states(np.array([0.3, 1.2, 2.0, 3.3, 4.1, 5.3]))
    loose = CoopSettings(iterations=40, tolerance=0.1)
    _, agents = together(short, 2, x0s, loose)
    quick = max(a.step.rounds for a in agents.values())
    assert quick <= 10
    _, agents = together(short, 2, x0s, dataclasses.replace(loose, min_iterations=16))
    rounds = {a.step.rounds for a in agents.values()}
    assert min(rounds) >= 16 and max(rounds) < 40, rounds
    assert all(a.step.finish for a in agents.values())


def box_free(kind, **controller):
    """Five satellites with thrust to spare: CentMPC's box never binds, so its answer is one
    linear solve and the comparison is not muddied by nearly free inputs on a bound."""
    s = Scenario().replace("ring", satellites=6, deorbit=1, seed=3).replace("run", steps=2)
    return s.replace("controller", kind=kind, thrust_n=500.0, **controller)


def test_the_closed_loop_approaches_centmpcs_with_the_iterations():
    central = run_in_process(box_free("centmpc")).traces
    assert set(central.qp_path.ravel()) == {PATH_CODES[QpPath.UNCONSTRAINED]}
    u_max = build(box_free("centmpc")).params.u_max_m_s2
    errors = []
    for k in (30, 1000):
        coop = run_in_process(box_free("dmpc-coop", iterations=k)).traces
        errors.append(np.abs(coop.accel_rtn_m_s2 - central.accel_rtn_m_s2).max() / u_max)
    assert errors[1] < 1e-6 < errors[0]  # scaled inputs: fractions of u_max


def test_over_relaxation_reaches_the_same_optimum_in_fewer_exchanges(short):
    thetas = [0.3, 0.9, 1.5, 2.1, 2.7, 3.3]
    x0s = ring_states(np.array(thetas), rho_m=np.linspace(-300, 300, len(thetas)))
    expected = solve_box_qp(*central_problem(short, x0s, 2))
    rounds = {}
    for relax in (1.0, 1.6):
        settings = CoopSettings(iterations=20_000, tolerance=1e-10, relax=relax)
        got, agents = together(short, 2, x0s, settings)
        v = np.concatenate([got[i].qp.v.ravel() for i in range(len(thetas))])
        np.testing.assert_allclose(v, expected, rtol=0, atol=1e-6)
        rounds[relax] = max(a.step.rounds for a in agents.values())
    assert rounds[1.6] < 0.8 * rounds[1.0], rounds


def lossy_rounds(params, p, x0s, settings, rounds, drop, seed=0):
    """One step of a ring's agents over links that lose each round message with probability
    ``drop``; yields, after each exchange, the pairs (holder, owner) whose messages both got
    through in it, with the agents."""
    rng = np.random.default_rng(seed)
    agents = {i: CoopAgent(i, params, p, settings) for i in range(len(x0s))}
    states = {i: x for i, x in enumerate(x0s)}
    values = {i: a.begin(states[i], {j: x for j, x in states.items() if j != i})
              for i, a in agents.items()}  # fmt: skip
    for _ in range(rounds):
        delivered = {(i, j) for i in agents for j in agents[i].step.ids if rng.random() >= drop}
        for i, agent in agents.items():
            agent.absorb({j: values[j] for j in agent.step.ids if (j, i) in delivered})
        values = {i: a.update() for i, a in agents.items()}
        yield {(i, j) for (i, j) in delivered if (j, i) in delivered}, agents


@pytest.mark.parametrize("edges", ["holder", "each-end"])
def test_under_loss_the_two_ends_of_an_edge_agree_whenever_a_round_got_through(short, edges):
    """A copy's owner adopts its holder's edge with each message: where both of a round's
    messages came, both ends hold the same consensus value and opposite duals (to rounding,
    1e-17 measured), whatever was lost before. Each end on its own (the textbook form) drifts
    apart after a one-sided loss (0.09 rad here)."""
    thetas = np.linspace(0.0, 2 * np.pi, 8, endpoint=False) + [0, 0, 0.05, 0, 0, -0.04, 0, 0]
    settings = CoopSettings(iterations=10_000, coop_edges=edges)
    x0s = ring_states(thetas, rho_m=30.0)
    worst = 0.0
    for both, agents in lossy_rounds(short, 2, x0s, settings, rounds=40, drop=0.3):
        for holder, owner in both:
            here, there = agents[holder].edges[owner], agents[owner].edges[holder]
            worst = max(worst, abs(here.z_copy - there.z_own), abs(here.u_copy + there.u_own))
    if edges == "holder":
        assert worst < 1e-12, worst
    else:
        assert worst > 1e-6, "the textbook form drifts (what the holder's edge prevents)"


def drifting_ring(params, settings, steps=80, count=20, decay=0.97, amplitude_rad=1e-4):
    """Each step's inputs against CentMPC's on the same states, for a ring whose slow
    ring-wide spacing mode decays ``decay`` a step (angles and rates consistent, box-free):
    per step, the relative distance and the largest difference (scaled: of u_max)."""
    central = CentralController(params, 2)
    agents = {i: CoopAgent(i, params, 2, settings) for i in range(count)}
    phase = np.sin(2 * np.pi * np.arange(count) / count)
    distances, largest = [], []
    for k in range(steps):
        x0s = ring_states(2 * np.pi * np.arange(count) / count + amplitude_rad * decay**k * phase)
        x0s[:, 4] = amplitude_rad * np.log(decay) / params.dt_s * decay**k * phase
        states = dict(enumerate(x0s))
        got, best = solve_together(agents, states), central.decide_all(states)
        v = np.concatenate([got[i].qp.v.ravel() for i in range(count)])
        v_best = np.concatenate([best[i].qp.v.ravel() for i in range(count)])
        distances.append(np.linalg.norm(v - v_best) / np.linalg.norm(v_best))
        largest.append(np.abs(v - v_best).max())
    assert {a.step.path for a in agents.values()} == {QpPath.UNCONSTRAINED}
    return np.array(distances), np.array(largest)


def test_the_drift_prediction_follows_a_drifting_optimum_closer(short):
    """Three exchanges a step lag a slowly drifting optimum (the ring-wide mode that ends a
    closed loop, docs/COOPERATIVE.md); starting each step moved on by the filtered drift
    follows it closer once the filter has settled (the last 20 of 80 steps: 0.050 falling to
    0.012, median 0.021, against 0.44 measured, at the default filter)."""
    plain, _ = drifting_ring(short, CoopSettings(iterations=3))
    predicted, _ = drifting_ring(short, CoopSettings(iterations=3, coop_drift=0.6))
    late, worst_plain = slice(60, None), np.min(plain[60:])
    assert np.median(predicted[late]) < 0.1 * worst_plain, (plain[late], predicted[late])
    assert np.max(predicted[late]) < 0.2 * worst_plain


def test_the_drift_prediction_moves_the_warm_start_not_the_optimum(short):
    """Iterated to tight tolerance every step, the inputs are CentMPC's to 1e-6 with the
    prediction at work (from the third step) as without it."""
    tight = dataclasses.replace(TIGHT, coop_drift=0.6, coop_drift_filter=0.5)
    _, largest = drifting_ring(short, tight, steps=8, amplitude_rad=1e-3)
    assert largest.max() < 1e-6, largest


def test_numpy_sum_is_numpys_sum_bit_for_bit():
    """The update's sums of a few edge values skip numpy where its order is plain addition:
    a numpy that changed its order would change the closed loop, and this would say so."""
    rng = np.random.default_rng(7)
    for n in range(0, 13):
        for _ in range(300):
            values = (rng.uniform(-1, 1, n) * 10.0 ** rng.integers(-6, 6, n)).tolist()
            assert numpy_sum(values) == float(np.sum(np.array(values))), (n, values)
