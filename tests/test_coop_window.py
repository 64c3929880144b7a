"""benchmarks/bench_coop_window.py, the windowed CentMPC of issue 43's study: a window that
holds the ring is CentMPC, and on fixed states the windows repeated converge to CentMPC's
optimum when no bound binds, but not, for a short window, after a deorbit (docs/
COOPERATIVE.md, "Windows instead of exchanges")."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from ringmpc.agents.central import CentralController
from ringmpc.messages.names import QpPath
from tests.test_cooperative import ring_states

_spec = importlib.util.spec_from_file_location(
    "coop_window", Path(__file__).resolve().parents[1] / "benchmarks" / "bench_coop_window.py"
)
window = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(window)

SATS = 40
DEORBITED = (4, 6, 17, 26, 34)  # the draw of seed 100


def after_a_deorbit() -> np.ndarray:
    even = np.arange(SATS) * 2 * np.pi / SATS
    return ring_states(np.delete(even, DEORBITED))


def nearly_even(seed: int = 3, rho_m: float = 20.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    scale = rho_m / 20.0
    thetas = np.arange(SATS) * 2 * np.pi / SATS + rng.normal(0.0, 3e-4 * scale, SATS)
    return ring_states(thetas, rho_m=rng.normal(0.0, rho_m, SATS))


def windowed(params, hops: int):
    return type("Windowed", (window.WindowedCentral,), {"hops": hops})(params, 2)


def worst_terminal_error(params, x0s, hops: int, repeats: int) -> list[float]:
    """The windows decided again and again on the same states (each from the terminal angles
    the last decision chose): the largest terminal-angle error to CentMPC's, rad, per repeat."""
    states = dict(enumerate(x0s))
    best = CentralController(params, 2).decide_all(states)
    m = CentralController(params, 2).model
    s0 = m.to_scaled_many(x0s)
    t_best = np.array([best[i].qp.v.ravel() @ m.g_theta for i in states]) + s0 @ m.phi_theta_end
    ctrl, errors = windowed(params, hops), []
    for _ in range(repeats):
        got = ctrl.decide_all(states)
        t = np.array([got[i].qp.v.ravel() @ m.g_theta for i in states]) + s0 @ m.phi_theta_end
        errors.append(float(np.max(np.abs(t - t_best))))
    return errors


@pytest.mark.parametrize("states", [after_a_deorbit, nearly_even])
def test_a_window_that_holds_the_ring_decides_as_centmpc(params, states):
    x0s = states()
    expected = CentralController(params, 2).decide_all(dict(enumerate(x0s)))
    got = windowed(params, hops=len(x0s)).decide_all(dict(enumerate(x0s)))
    for i, decision in expected.items():
        np.testing.assert_array_equal(got[i].qp.v, decision.qp.v)


def test_with_no_bound_binding_the_windows_diverge_at_their_boundary_gain(params):
    """Restricted Schwarz with the last step's values at the window's edge: each satellite's
    answer amplifies the error it took in from outside. Repeated on fixed states, the error
    grows by the map's spectral radius (bench_coop_window.boundary_gain) a repeat."""
    x0s = nearly_even(rho_m=1e-6)
    gain = window.boundary_gain(params, SATS, neighbors=2, hops=6)
    errors = worst_terminal_error(params, x0s, hops=6, repeats=10)
    assert gain > 2.0
    assert errors[-1] < 1e-3  # still far from any bound: the map is linear
    growth = (errors[-1] / errors[-5]) ** 0.25  # the dominant mode takes over slowly
    assert 0.85 * gain < growth < 1.02 * gain


def test_after_a_deorbit_a_short_window_stalls_where_a_long_one_converges(params):
    x0s = after_a_deorbit()
    assert {d.qp.path for d in CentralController(params, 2).decide_all(
        dict(enumerate(x0s))).values()} == {QpPath.CLARABEL}  # fmt: skip
    long = worst_terminal_error(params, x0s, hops=14, repeats=10)
    short = worst_terminal_error(params, x0s, hops=5, repeats=6)
    assert long[-1] < 1e-5
    assert min(short) > 1e-2  # 0.06 rad throughout: the gap's pull reaches past 5 hops


def test_centmpcs_optimum_is_the_windows_fixed_point_only_with_the_edge_terms_whole(params):
    """With the edge's terms as flown (weight 1) CentMPC's answer is the windows' fixed point,
    unstable though it is; weighted down (stable) or dropped, the fixed point moves off it."""
    outer, inner, exact = window.window_maps(params, 35, neighbors=2, hops=9, edge_weight=1.0)
    np.testing.assert_allclose(np.linalg.solve(np.eye(35) - outer, inner), exact, atol=1e-9)
    assert window.boundary_gain(params, 35, 2, 9, edge_weight=0.03) < 1.0
    assert window.fixed_point_error(params, 35, 2, 9, edge_weight=0.03) > 0.05
    assert window.fixed_point_error(params, 35, 2, 17, edge_weight=1.0) == 0.0  # the ring
