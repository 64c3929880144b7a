"""Short seeded closed-loop runs: every controller closes the gap a deorbit left."""

from __future__ import annotations

import numpy as np
import pytest

from ringmpc.orchestrator.scenario import Scenario, build
from ringmpc.orchestrator.sim.metrics import equal_spacing_error_rad, position_error_km
from ringmpc.orchestrator.sim.runner import run_in_process


def small_scenario(kind: str, steps: int = 48) -> Scenario:
    return (
        Scenario()
        .replace("ring", satellites=16, deorbit=1, seed=3)
        .replace("controller", kind=kind)
        .replace("run", steps=steps)
    )


@pytest.fixture(scope="module")
def runs():
    return {kind: run_in_process(small_scenario(kind)) for kind in ("fd-mpc", "dmpc-is", "centmpc")}


def worst_spacing_error_deg(traces, k):
    return float(np.degrees(np.max(np.abs(equal_spacing_error_rad(traces.cyl[k, :, 1])))))


@pytest.mark.parametrize(("kind", "shrink"), [("fd-mpc", 0.9), ("dmpc-is", 0.7), ("centmpc", 0.7)])
def test_the_equidistance_error_shrinks(runs, kind, shrink):
    tr = runs[kind].traces
    start, end = worst_spacing_error_deg(tr, 0), worst_spacing_error_deg(tr, -1)
    assert start > 5.0, "one deorbit in 16 leaves a gap of about 11 degrees"
    assert end < shrink * start, f"{kind}: {start:.2f} deg -> {end:.2f} deg"


def test_information_sharing_beats_sensing_alone(runs):
    fd, dmpc = (worst_spacing_error_deg(runs[k].traces, -1) for k in ("fd-mpc", "dmpc-is"))
    assert dmpc < fd


def test_thrust_respects_the_box_and_the_orbit_is_kept(runs):
    u_max = build(small_scenario("fd-mpc")).params.u_max_m_s2
    for out in runs.values():
        tr = out.traces
        assert np.max(np.abs(tr.accel_rtn_m_s2)) <= u_max * (1 + 1e-9)
        assert np.all(tr.accel_rtn_m_s2[..., 2] == 0.0), "z is not controlled"
        assert np.max(np.abs(tr.cyl[..., 0])) < 100e3, "rho stays far below R"


def test_the_run_is_deterministic():
    a = run_in_process(small_scenario("dmpc-is", steps=6)).traces
    b = run_in_process(small_scenario("dmpc-is", steps=6)).traces
    np.testing.assert_array_equal(a.eci_m, b.eci_m)
    np.testing.assert_array_equal(a.accel_rtn_m_s2, b.accel_rtn_m_s2)


def test_position_error_of_an_even_ring_is_zero(ref):
    count = 9
    thetas = 2 * np.pi * np.arange(count) / count
    r = ref.radius_m * np.column_stack([np.cos(thetas), np.sin(thetas), np.zeros(count)])
    err = position_error_km(r, thetas, ref.radius_m)
    assert err["mean"] < 1e-9 and err["max"] < 1e-9
    r[0] *= 1.001  # 6.9 km outward: D_0 and its neighbors' distances change
    assert position_error_km(r, thetas, ref.radius_m)["max"] > 0.1
