"""Mean guidance (plant/mean_states.py): an inclined ring under J2 is told its mean states.

Physics against analytic solutions: the short-periodic radius that the map removes is J2's
first-order term, R_e^2 J2 sin^2 i / (4 a) cos 2u, for a circular orbit. The chief's node
regresses as the ring's satellites do (their osculating nodes averaged over twelve phases) and
as the first-order rate -3/2 n J2 (R_e / a)^2 cos i says. In closed loop, the controllers told
the mean states spend the two-body run's delta-v, where told the osculating states they spend
four times as much. The paper's two-body runs are told the truth, as before."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ringmpc.orchestrator.scenario import Scenario, ScenarioError, build
from ringmpc.orchestrator.sim.results import summarize
from ringmpc.orchestrator.sim.runner import run_in_process
from ringmpc.plant.frames import eci_to_cylindrical
from ringmpc.plant.mean_states import mean_cylindrical
from ringmpc.plant.protocol import build_plant

J2, R_E = 1.08262668e-3, 6378137.0  # brahe's, which the plant's zonal field uses
INCLINED = {
    "orbit.altitude_m": 550e3, "orbit.inclination_deg": 53.0, "ring.satellites": 12,
    "ring.deorbit_ids": [3], "ring.deorbit": 1, "plant.forces": ["two-body", "j2"],
}  # fmt: skip


@pytest.fixture(scope="module")
def free_ring():
    """The 12 satellites of the inclined ring flying free for three orbits, 60 s apart:
    (built, times, osculating cylindrical, mean cylindrical, ECI states)."""
    run = build(Scenario().with_fields(INCLINED | {"ring.deorbit_ids": [], "ring.deorbit": 0,
                                                   "controller.dt_s": 60.0}))  # fmt: skip
    plant, ref = build_plant(run.world), run.reference
    steps = int(3 * 2 * math.pi / ref.mean_motion_rad_s / 60.0)
    t, osc, mean, eci = [], [], [], []
    for _ in range(steps):
        t.append(plant.t_s)
        eci.append(plant.state_eci.copy())
        osc.append(eci_to_cylindrical(plant.state_eci, plant.t_s, ref))
        mean.append(mean_cylindrical(plant.state_eci, plant.t_s, ref, 2))
        plant.advance(np.zeros((12, 3)))
    return run, np.array(t), np.array(osc), np.array(mean), np.array(eci)


def test_the_mean_states_keep_tens_of_metres_of_the_kilometres_of_short_periodic_motion(free_ring):
    run, _, osc, mean, _ = free_ring
    spread = {name: np.ptp(c[:, :, j], axis=0).max() for name, c in (("osc", osc), ("mean", mean))
              for j in (0,)}  # fmt: skip
    assert spread["osc"] > 1900.0 and spread["mean"] < 30.0, spread  # rho, m
    z_osc, z_mean = (np.ptp(c[:, :, 2], axis=0).max() for c in (osc, mean))
    assert z_osc > 4000.0 and z_mean < 15.0, (z_osc, z_mean)
    # the gaps between neighbors: what the controllers space (m along the ring)
    gaps = [np.ptp(np.diff(np.unwrap(c[:, :, 1], axis=1), axis=1), axis=0).max()
            * run.reference.radius_m for c in (osc, mean)]  # fmt: skip
    assert gaps[0] > 1000.0 and gaps[1] < 200.0, gaps
    # a satellite on the chief's mean orbit is at rest: no common drift, no common offset
    assert abs(np.mean(mean[:, :, 4])) * run.reference.radius_m < 0.01  # m/s
    assert abs(np.mean(mean[:, :, 0])) < 15.0  # m


def test_what_is_removed_is_j2s_first_order_short_periodic_radius(free_ring):
    run, t, osc, mean, _ = free_ring
    ref = run.reference
    u = (osc[:, :, 1] + ref.mean_motion_rad_s * t[:, None]).ravel()
    removed = (osc[:, :, 0] - mean[:, :, 0]).ravel()
    design = np.column_stack([np.ones_like(u), np.cos(2 * u), np.sin(2 * u)])
    (_, c2, s2), *_ = np.linalg.lstsq(design, removed, rcond=None)
    a = ref.mean_sma_m
    expected = J2 * R_E**2 * math.sin(ref.inclination_rad) ** 2 / (4.0 * a)  # ~1014 m here
    assert math.hypot(c2, s2) == pytest.approx(expected, rel=0.02)
    assert c2 == pytest.approx(expected, rel=0.03)  # in phase with cos 2u


def test_the_chief_regresses_as_the_ring_does(free_ring):
    run, t, _, _, eci = free_ring
    ref = run.reference
    h = np.cross(eci[:, :, :3], eci[:, :, 3:])
    nodes = np.unwrap(np.arctan2(h[..., 0], -h[..., 1]), axis=0).mean(axis=1)
    ring_rate = np.polyfit(t, nodes, 1)[0]  # twelve phases: the short-periodic terms cancel
    assert ref.raan_rate_rad_s == pytest.approx(ring_rate, rel=1e-4)
    n, a = ref.keplerian_rate_rad_s, ref.mean_sma_m
    first_order = -1.5 * n * J2 * (R_E / a) ** 2 * math.cos(ref.inclination_rad)
    assert ref.raan_rate_rad_s == pytest.approx(first_order, rel=5e-3)


def test_guidance_is_mean_where_zonal_terms_fly_an_inclined_ring_and_the_truth_elsewhere():
    assert build(Scenario().with_fields(INCLINED)).world.guidance == "mean"
    assert build(Scenario()).world.guidance == "osculating"  # the paper: two-body, equator
    equator = INCLINED | {"orbit.inclination_deg": 0.0}
    assert build(Scenario().with_fields(equator)).world.guidance == "osculating"
    told = INCLINED | {"controller.guidance": "osculating"}
    assert build(Scenario().with_fields(told)).world.guidance == "osculating"
    with pytest.raises(ScenarioError, match=r"^controller.guidance: mean needs zonal terms"):
        Scenario().with_fields({"controller.guidance": "mean"})
    keplerian = INCLINED | {"controller.guidance": "mean", "plant.chief": "keplerian"}
    with pytest.raises(ScenarioError, match="the zonal chief"):
        Scenario().with_fields(keplerian)


def test_the_paper_is_told_the_truth_and_records_no_mean_states():
    out = run_in_process(build(Scenario().with_fields({"run.steps": 3})))
    assert out.traces.mean_cyl is None
    result = summarize(out)
    assert result["guidance"] == "osculating" and "mean_elements" not in result


@pytest.fixture(scope="module")
def closed_loops():
    """The inclined ring re-spaced by DMPC-IS, told the osculating or the mean states, and
    the same ring in two-body (150 steps: the re-spacing, where the extra delta-v goes)."""
    base = INCLINED | {"run.steps": 150}
    runs = {
        "two-body": base | {"plant.forces": ["two-body"]},
        "osculating": base | {"controller.guidance": "osculating"},
        "mean": base,
    }
    return {name: summarize(run_in_process(build(Scenario().with_fields(f))))
            for name, f in runs.items()}  # fmt: skip


def test_told_the_mean_states_the_ring_spends_what_it_spends_in_two_body(closed_loops):
    dv = {name: r["delta_v_m_s"] for name, r in closed_loops.items()}
    assert dv["mean"] <= 1.02 * dv["two-body"], dv
    assert dv["osculating"] > 1.5 * dv["two-body"], dv  # fighting the short-periodic motion
    mean = closed_loops["mean"]
    assert mean["guidance"] == "mean" and set(mean["mean_elements"]) == {
        "position_error_km", "position_error_history_km",
    }  # fmt: skip
    # re-spacing as in two-body: the mean-element error follows the two-body run's
    mine = mean["mean_elements"]["position_error_history_km"]["mean"]
    theirs = closed_loops["two-body"]["position_error_history_km"]["mean"]
    assert np.allclose(mine, theirs, rtol=0.05, atol=0.05), (mine, theirs)


@pytest.mark.swarm
def test_the_swarm_tells_its_agents_the_mean_states_as_the_run_does(tmp_path):
    from tests.swarm_equal import TRACES, swarm_matches_run

    scenario = Scenario().with_fields(INCLINED | {"run.steps": 12})
    result, expected = swarm_matches_run(scenario, tmp_path, (*TRACES, "mean_cyl"))
    assert result["guidance"] == "mean"
    assert result["mean_elements"] == summarize(expected)["mean_elements"]
