"""The mean states an inclined ring is told (plant/mean_states.py), against the physics.

Satellites on one mean orbit are made exactly: one free orbit of the chief's start, sampled at
twelve times and each turned back about the pole by the node's regression over its time (the
zonal field is axisymmetric). Told, they are equal-spaced and at rest to millimetres; brahe's
first-order Brouwer-Lyddane map, which mean guidance used before, told them 8.4 m apart and
drifting 0.017 m/s. The short-periodic table agrees with a numerical orbit average of each
satellite (flown free half an orbit back and forward) to a common offset, which the chief's
mean cancels; rho is the distance, which a cross-track offset does not lower."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ringmpc.orchestrator.scenario import Scenario, build
from ringmpc.orchestrator.sim.runner import run_in_process
from ringmpc.plant.chief import mean_orbit_states
from ringmpc.plant.dynamics import two_body_rhs
from ringmpc.plant.elements import keplerian_eci, osculating_elements
from ringmpc.plant.frames import eci_to_cylindrical
from ringmpc.plant.mean_states import free_chief, mean_cylindrical
from ringmpc.plant.protocol import build_plant
from ringmpc.plant.world import Plant

EVERY_FORCE = ["two-body", "zonal", "drag", "srp", "sun", "moon"]
FREE = {
    "orbit.altitude_m": 550e3, "orbit.inclination_deg": 53.0, "ring.satellites": 12,
    "ring.deorbit_ids": [], "ring.deorbit": 0, "plant.forces": ["two-body", "j2"],
    "controller.dt_s": 355.0,
}  # fmt: skip


def turned(x: np.ndarray, angle_rad: float) -> np.ndarray:
    """(M, 6) ECI states turned by ``angle_rad`` about the pole."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return np.hstack([x[:, :3] @ rot.T, x[:, 3:] @ rot.T])


def chief_start(ref) -> np.ndarray:
    return mean_orbit_states(ref.mean_sma_m, ref.inclination_rad, ref.raan_rad, 0.0,
                             ref.mu_m3_s2)  # fmt: skip


@pytest.fixture(scope="module")
def j2_plant():
    run = build(Scenario().with_fields(FREE))
    return build_plant(run.world), run.reference


def test_satellites_on_one_mean_orbit_are_told_equal_gaps_and_no_drift(j2_plant):
    plant0, ref = j2_plant
    rhs = two_body_rhs(ref.mu_m3_s2, None, plant0.perturb.accel)
    t = np.arange(12) * ref.period_s / 12
    sol = solve_ivp(rhs, (0.0, t[-1]), chief_start(ref)[0], method="DOP853", t_eval=t,
                    rtol=1e-12, atol=1e-6)  # fmt: skip
    state = np.vstack(
        [turned(x[None], -ref.raan_rate_rad_s * tk) for x, tk in zip(sol.y.T, t, strict=True)]
    )
    plant = Plant(ref, 355.0, list(range(12)), state, plant0.settings, plant0.perturb,
                  guidance="mean")  # fmt: skip
    told, osc = [], []
    for _ in range(33):  # two orbits
        told.append(plant.told(None))
        osc.append(eci_to_cylindrical(plant.state_eci, plant.t_s, ref))
        plant.advance(np.zeros((12, 3)))
    told, osc = np.array(told), np.array(osc)
    r = ref.radius_m

    def gap_spread_m(c):
        gaps = np.diff(np.unwrap(c[:, :, 1], axis=1), axis=1) * r
        return np.abs(gaps - gaps.mean()).max()

    assert gap_spread_m(osc) > 400.0  # the short-periodic motion itself
    assert gap_spread_m(told) < 0.05
    assert np.abs(told[:, :, 4]).max() * r < 1e-3  # along-track drift, m/s
    assert np.abs(told[:, :, 0]).max() < 0.05 and np.ptp(told[:, :, 2]) < 0.5  # rho, z (m)


def test_a_cross_track_offset_does_not_lower_rho(j2_plant):
    _, ref = j2_plant
    x0 = chief_start(ref)
    offset_m = 2500.0  # the nodes' spread after re-spacing
    x1 = turned(x0, offset_m / (ref.mean_sma_m * math.sin(ref.inclination_rad)))
    told = mean_cylindrical(np.vstack([x0, x1]), 0.0, ref, 2)
    z = told[1, 2] - told[0, 2]
    assert abs(z) == pytest.approx(offset_m, rel=0.01)
    assert abs(told[1, 0] - told[0, 0]) < 1e-3  # m
    assert abs(told[1, 3] - told[0, 3]) < 1e-6  # rho_dot, m/s
    # the projection on the chief's plane reads the satellite z^2 / 2r low
    proj = eci_to_cylindrical(np.vstack([x0, x1]), 0.0, ref)
    low = -(z**2) / (2.0 * np.linalg.norm(x0[0, :3]))
    assert proj[1, 0] - proj[0, 0] == pytest.approx(low, rel=0.02)


def orbit_average(x: np.ndarray, ref, accel) -> np.ndarray:
    """(M, 6) ECI -> (M, 6) elements averaged over the free motion half an orbit back and
    forward (48 samples, the trapezoid rule); node and lambda less the reference's rates."""
    rhs = two_body_rhs(ref.mu_m3_s2, None, accel)
    tau = np.linspace(-ref.period_s / 2, ref.period_s / 2, 49)
    kw = {"method": "DOP853", "rtol": 1e-11, "atol": 1e-6}
    back = solve_ivp(rhs, (0.0, tau[0]), x.ravel(), t_eval=tau[:25][::-1], **kw)
    fwd = solve_ivp(rhs, (0.0, tau[-1]), x.ravel(), t_eval=tau[24:], **kw)
    ys = np.concatenate([back.y[:, ::-1], fwd.y[:, 1:]], axis=1).T.reshape(49, len(x), 6)
    el, _ = osculating_elements(ys, ref.mu_m3_s2)
    for col, rate in ((4, ref.raan_rate_rad_s), (5, ref.mean_motion_rad_s)):
        ang = el[:, :, col] - rate * tau[:, None]
        el[:, :, col] = el[24, :, col] + np.angle(np.exp(1j * (ang - el[24, :, col])))
    w = np.full(49, 1 / 48)
    w[0] = w[-1] = 0.5 / 48
    return np.einsum("s,smj->mj", w, el)


def test_the_table_agrees_with_each_satellites_orbit_average_under_every_force():
    run = build(Scenario().with_fields(FREE | {"plant.forces": EVERY_FORCE}))
    plant, ref = build_plant(run.world), run.reference
    degree = plant.perturb.model.degree
    zonal = free_chief(ref, degree)
    from ringmpc.plant.forces import ForceModel, Perturbations, Spacecraft

    model = ForceModel(forces=("zonal",), zonal_degree=degree)
    accel = Perturbations(model, Spacecraft((1.0,), (0.0,), (0.0,), (0.0,), (0.0,)),
                          ref.mu_m3_s2).accel  # fmt: skip
    a = ref.mean_sma_m
    metres = np.array([1.0, a, a, a, a * math.sin(ref.inclination_rad), a])
    for _ in range(20):  # past three orbits: the table has been refreshed
        plant.advance(np.zeros((12, 3)))
    el, u = osculating_elements(plant.state_eci, ref.mu_m3_s2)
    table = el - zonal.orbit(plant.t_s).short_periodic(u)
    diff = table - orbit_average(plant.state_eci, ref, accel)
    diff[:, 4:] = np.angle(np.exp(1j * diff[:, 4:]))
    # satellite to satellite (a common offset cancels against the chief's mean)
    assert np.ptp(diff * metres, axis=0).max() < 0.15, np.ptp(diff * metres, axis=0)


def test_the_free_chiefs_fits_join_from_orbit_to_orbit():
    run = build(Scenario().with_fields(FREE | {"plant.forces": EVERY_FORCE}))
    ref = run.reference
    chief = free_chief(ref, build_plant(run.world).perturb.model.degree)
    a = ref.mean_sma_m
    metres = np.array([1.0, a, a, a, a * math.sin(ref.inclination_rad), a])
    for j in (1, 2):
        t = j * ref.period_s
        before, after = chief.orbit(t - 1.0).chief(t), chief.orbit(t).chief(t)
        assert np.abs((after - before) * metres).max() < 0.1  # m
    # the chief's eccentricity vector does move (J3): what a table fixed once would miss
    drift = chief.orbit(0.0).rate[1:3] * a * ref.period_s
    assert np.hypot(*drift) > 20.0  # m an orbit (24)


def test_keplerian_elements_round_trip(j2_plant):
    _, ref = j2_plant
    x = chief_start(ref)
    el, _ = osculating_elements(x, ref.mu_m3_s2)
    assert np.allclose(keplerian_eci(el, ref.mu_m3_s2), x, rtol=0, atol=1e-6)


def test_two_body_rings_are_told_the_truth():
    out = run_in_process(build(Scenario().with_fields(FREE | {"plant.forces": ["two-body"],
                                                              "run.steps": 3})))  # fmt: skip
    assert out.traces.mean_cyl is None
    run = build(Scenario().with_fields(FREE | {"plant.forces": ["two-body"]}))
    plant = build_plant(run.world)
    assert plant.guidance == "osculating" and plant.told(plant.cylindrical()) is None


def test_one_table_tells_every_plane_of_a_shell(j2_plant):
    _, ref = j2_plant
    turn = 2.0 * math.pi / 72 * 5  # plane 5 of 72
    plane = dataclasses.replace(ref, raan_rad=ref.raan_rad + turn)
    x = turned(chief_start(ref), turn)
    t_s = 3000.0
    own = mean_cylindrical(x, t_s, plane, 2)  # plane 5's own chief and table
    shared = mean_cylindrical(x, t_s, ref, 2, np.array([plane.raan_rad]))  # plane 0's
    assert np.allclose(own[:, [0, 2, 3, 5]], shared[:, [0, 2, 3, 5]], rtol=0, atol=1e-6)
    assert abs(own[0, 1] - shared[0, 1]) * ref.radius_m < 1e-6
    assert abs(own[0, 4] - shared[0, 4]) * ref.radius_m < 1e-9  # m/s
