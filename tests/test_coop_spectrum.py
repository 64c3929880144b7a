"""benchmarks/bench_coop_spectrum.py: its exchange on arrays is dmpc-coop's own
(agents/cooperative.py), and its mode-by-mode rates are those of the agents' iteration."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from ringmpc.agents.cooperative import CoopAgent, penalty_terms
from ringmpc.agents.params import CoopSettings
from ringmpc.agents.qp import scaled_model
from ringmpc.messages.names import QpPath
from tests.test_cooperative import ring_states

_spec = importlib.util.spec_from_file_location(
    "coop_spectrum", Path(__file__).resolve().parents[1] / "benchmarks" / "bench_coop_spectrum.py"
)
spectrum = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(spectrum)


def agents_rounds(params, p, x0s, rounds, rho):
    """The terminal angle of every agent after each of ``rounds`` exchanges, perfect links,
    with each agent's t0 and c."""
    settings = CoopSettings(iterations=rounds + 1, rho=rho)
    agents = {i: CoopAgent(i, params, p, settings) for i in range(len(x0s))}
    states = dict(enumerate(x0s))
    values = {i: a.begin(states[i], {j: x for j, x in states.items() if j != i})
              for i, a in agents.items()}  # fmt: skip
    t0 = np.array([agents[i].step.t0 for i in range(len(x0s))])
    c = np.array([agents[i].step.c for i in range(len(x0s))])
    ts = [np.array([values[i].t for i in range(len(x0s))])]
    for _ in range(rounds - 1):
        for agent in agents.values():
            agent.absorb({j: values[j] for j in agent.step.ids})
        values = {i: a.update() for i, a in agents.items()}
        ts.append(np.array([values[i].t for i in range(len(x0s))]))
    paths = {a.step.path for a in agents.values()}
    return np.array(ts), t0, c, paths


@pytest.mark.parametrize("p", [2, 4])
@pytest.mark.parametrize("scale", [1.0, 0.4])
def test_the_array_exchange_repeats_the_agents_updates(params, p, scale):
    """A ring of 12 a few metres off its slots (no bound binds): the array exchange, started
    from the same empty edges, gives every agent's terminal angle after each of 30 exchanges
    to 1e-12 of the largest, at the default penalty and another."""
    n = 12
    rng = np.random.default_rng(p)
    thetas = np.linspace(0.0, 2 * np.pi, n, endpoint=False) + rng.normal(0.0, 2e-6, n)
    x0s = ring_states(thetas, rho_m=rng.normal(0.0, 3.0, n), rho_dot=rng.normal(0.0, 1e-4, n))
    w, gamma = penalty_terms(scaled_model(params))
    rho = scale * math.sqrt(w / gamma)
    ts, t0, c, paths = agents_rounds(params, p, x0s, 30, rho)
    assert paths == {QpPath.UNCONSTRAINED}
    zc = uc = np.zeros((n, p))
    for k in range(30):
        zc, uc, t = spectrum.ring_exchange(zc, uc, t0, c, w, gamma, rho, 1.8)
        np.testing.assert_allclose(t, ts[k], rtol=0, atol=1e-12 * np.abs(ts).max())


def test_the_rates_predict_how_fast_the_agents_common_mode_settles(params):
    """The slowest mode is the common one (theta = 0): the agents' error against the exact
    optimum (each agent's own, evenly spaced) then falls by the predicted rate per exchange
    (within 5 % of its distance to 1, over exchanges 200-400 of a 16-satellite ring, p = 4)."""
    n, p = 16, 4
    w, gamma = penalty_terms(scaled_model(params))
    rho = math.sqrt(w / gamma)
    theta, rates = spectrum.mode_rates(p, w, gamma, rho, 1.8, modes=n // 2)
    assert theta[int(np.argmax(rates))] == 0.0
    x0s = ring_states(np.linspace(0.0, 2 * np.pi, n, endpoint=False), rho_dot=2e-4)
    ts, t0, c, _ = agents_rounds(params, p, x0s, 401, rho)
    assert np.abs(c).max() < 1e-12  # evenly spaced: the optimum is each agent's own t0
    err = np.abs(ts - t0).max(axis=1)
    per_exchange = (err[400] / err[200]) ** (1 / 200)
    assert per_exchange == pytest.approx(rates.max(), rel=0.05 * (1 - rates.max()))


def test_the_fastest_penalty_falls_as_one_over_p(params):
    """Across p = 2..10 the fastest penalty of a scan is rho p = 1.2..1.8 sqrt(w / gamma), and
    there the slowest mode takes the same exchanges per e-fold (within 15 %), for every p. The
    default, sqrt(w / gamma) for every p, is 5x slower than that at p = 10."""
    w, gamma = penalty_terms(scaled_model(params))
    rho0 = math.sqrt(w / gamma)
    scales = np.geomspace(0.5, 4.0, 22)
    best = {}
    for p in (2, 4, 6, 8, 10):
        rates = [spectrum.efolds(spectrum.mode_rates(p, w, gamma, s * rho0 / p, 1.8, modes=16)[1])
                 for s in scales]  # fmt: skip
        k = int(np.argmin(rates))
        best[p] = (scales[k], rates[k])
        assert 1.2 <= scales[k] <= 1.8, (p, scales[k])
    fastest = [r for _, r in best.values()]
    assert max(fastest) <= 1.15 * min(fastest), best
    at_rho0 = spectrum.efolds(spectrum.mode_rates(10, w, gamma, rho0, 1.8)[1])
    assert at_rho0 > 5 * best[10][1]
