"""The two-body plant against analytic and independently integrated solutions.

Every reference solution here is written from scratch in the test (Kepler's equation, the
polar-coordinate equations of motion) so a shared mistake with the plant cannot hide.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from ringmpc.agents.model import discrete_hcw
from ringmpc.plant.dynamics import propagate
from ringmpc.plant.frames import cylindrical_to_eci, eci_to_cylindrical
from ringmpc.plant.orbit import ReferenceOrbit
from ringmpc.plant.sensing import sensed_sets
from ringmpc.plant.spec import IntegratorSettings
from ringmpc.plant.world import Plant, ring_initial_state

REF = ReferenceOrbit()
MU = REF.mu_m3_s2
TWO_PI = 2.0 * np.pi
HCW_STEP_S = 355.0


def wrapped(angle_rad):
    """Angle difference mapped to [-pi, pi)."""
    return np.remainder(np.asarray(angle_rad) + np.pi, TWO_PI) - np.pi


def rotation_x(angle_rad: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rotation_z(angle_rad: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def solve_kepler(mean_anomaly_rad: float, eccentricity: float) -> float:
    """Eccentric anomaly E with E - e sin E = M, by Newton's method."""
    ecc_anomaly = mean_anomaly_rad if eccentricity < 0.8 else np.pi
    for _ in range(50):
        step = (ecc_anomaly - eccentricity * np.sin(ecc_anomaly) - mean_anomaly_rad) / (
            1.0 - eccentricity * np.cos(ecc_anomaly)
        )
        ecc_anomaly -= step
        if abs(step) < 1e-15:
            break
    return ecc_anomaly


def kepler_state(
    semi_major_m: float,
    eccentricity: float,
    inclination_rad: float,
    raan_rad: float,
    arg_perigee_rad: float,
    mean_anomaly_rad: float,
    mu: float = MU,
) -> np.ndarray:
    """ECI [r, v] (6,) of an elliptic orbit from classical elements."""
    ecc_anomaly = solve_kepler(mean_anomaly_rad, eccentricity)
    cos_e, sin_e = np.cos(ecc_anomaly), np.sin(ecc_anomaly)
    root = np.sqrt(1.0 - eccentricity**2)
    radius = semi_major_m * (1.0 - eccentricity * cos_e)
    r_pf = semi_major_m * np.array([cos_e - eccentricity, root * sin_e, 0.0])
    v_pf = np.sqrt(mu * semi_major_m) / radius * np.array([-sin_e, root * cos_e, 0.0])
    rot = rotation_z(raan_rad) @ rotation_x(inclination_rad) @ rotation_z(arg_perigee_rad)
    return np.concatenate([rot @ r_pf, rot @ v_pf])


ECCENTRIC_ELEMENTS = dict(
    semi_major_m=REF.radius_m,  # same period as the reference orbit
    eccentricity=0.01,
    inclination_rad=np.radians(30.0),
    raan_rad=0.7,
    arg_perigee_rad=1.1,
    mean_anomaly_rad=0.4,
)


def ring_with_eccentric_satellite() -> np.ndarray:
    """Eight satellites on the reference orbit plus one on an e = 0.01, 30 deg orbit."""
    return np.vstack([ring_initial_state(8, REF), kepler_state(**ECCENTRIC_ELEMENTS)])


def coast_one_period(state_eci: np.ndarray, steps: int = 16) -> Plant:
    plant = Plant(REF, REF.period_s / steps, range(len(state_eci)), state_eci)
    for _ in range(steps):
        plant.advance(np.zeros((len(state_eci), 3)))
    return plant


def specific_energy(state_eci: np.ndarray) -> np.ndarray:
    r = np.linalg.norm(state_eci[:, :3], axis=1)
    return 0.5 * np.sum(state_eci[:, 3:] ** 2, axis=1) - MU / r


def test_zero_thrust_orbit_returns_to_its_start_after_one_period():
    start = ring_with_eccentric_satellite()
    plant = coast_one_period(start)
    assert plant.step_index == 16
    assert plant.t_s == pytest.approx(REF.period_s, rel=1e-15)
    position_error_m = np.linalg.norm(plant.state_eci[:, :3] - start[:, :3], axis=1)
    velocity_error_m_s = np.linalg.norm(plant.state_eci[:, 3:] - start[:, 3:], axis=1)
    assert position_error_m.max() < 1.0, f"position misses closure by {position_error_m} m > 1 m"
    assert velocity_error_m_s.max() < 1e-3, (
        f"velocity misses closure by {velocity_error_m_s} m/s > 1 mm/s"
    )


def test_zero_thrust_conserves_energy_and_angular_momentum_over_one_orbit():
    start = ring_with_eccentric_satellite()
    end = coast_one_period(start).state_eci
    energy_0, energy_1 = specific_energy(start), specific_energy(end)
    energy_rel = np.abs(energy_1 - energy_0) / np.abs(energy_0)
    assert energy_rel.max() < 1e-10, (
        f"specific energy drifts by {np.abs(energy_1 - energy_0)} J/kg "
        f"(relative {energy_rel}) > 1e-10 relative"
    )
    h_0 = np.cross(start[:, :3], start[:, 3:])
    h_1 = np.cross(end[:, :3], end[:, 3:])
    h_rel = np.linalg.norm(h_1 - h_0, axis=1) / np.linalg.norm(h_0, axis=1)
    assert h_rel.max() < 1e-10, (
        f"angular momentum vector drifts by {np.linalg.norm(h_1 - h_0, axis=1)} m^2/s "
        f"(relative {h_rel}) > 1e-10 relative"
    )


def test_kepler_helper_matches_a_circular_orbit_and_closes_after_a_period():
    circular = kepler_state(REF.radius_m, 0.0, 0.0, 0.0, 0.0, 0.0)
    np.testing.assert_allclose(
        circular, [REF.radius_m, 0, 0, 0, np.sqrt(MU / REF.radius_m), 0], atol=1e-9
    )
    elements = dict(ECCENTRIC_ELEMENTS, eccentricity=0.3)
    start = kepler_state(**elements)
    elements["mean_anomaly_rad"] += TWO_PI
    np.testing.assert_allclose(kepler_state(**elements), start, rtol=1e-12, atol=1e-6)
    # Energy gives back the semi-major axis: -mu / (2 a).
    assert specific_energy(start[None])[0] == pytest.approx(-MU / (2.0 * REF.radius_m), 1e-12)


def test_zero_thrust_matches_an_independent_kepler_solution_of_an_elliptic_orbit():
    semi_major_m = REF.radius_m + 200e3
    elements = dict(
        semi_major_m=semi_major_m,
        eccentricity=0.05,
        inclination_rad=np.radians(51.6),
        raan_rad=2.3,
        arg_perigee_rad=-0.8,
        mean_anomaly_rad=0.25,
    )
    period_s = TWO_PI * np.sqrt(semi_major_m**3 / MU)
    dt_s = 0.37 * period_s
    start = kepler_state(**elements)
    got, nfev = propagate(start[None], dt_s, MU)
    elements["mean_anomaly_rad"] += TWO_PI * 0.37
    expected = kepler_state(**elements)
    position_error_m = np.linalg.norm(got[0, :3] - expected[:3])
    velocity_error_m_s = np.linalg.norm(got[0, 3:] - expected[3:])
    assert nfev > 0
    assert position_error_m < 1.0, f"plant is {position_error_m} m from Kepler after 0.37 T (> 1 m)"
    assert velocity_error_m_s < 1e-3, (
        f"plant velocity is {velocity_error_m_s} m/s from Kepler after 0.37 T (> 1 mm/s)"
    )


def polar_rhs(a_r: float, a_t: float):
    """In-plane motion in polar (r, phi) with thrust fixed in the radial/along-track frame."""

    def rhs(_t, y):
        r, phi, r_dot, phi_dot = y
        r_ddot = r * phi_dot**2 - MU / r**2 + a_r
        phi_ddot = (a_t - 2.0 * r_dot * phi_dot) / r
        return [r_dot, phi_dot, r_ddot, phi_ddot]

    return rhs


def polar_to_eci(r, phi, r_dot, phi_dot) -> np.ndarray:
    c, s = np.cos(phi), np.sin(phi)
    return np.array(
        [r * c, r * s, 0.0, r_dot * c - r * phi_dot * s, r_dot * s + r * phi_dot * c, 0.0]
    )


@pytest.mark.parametrize(
    ("a_r", "a_t"), [(-5e-4, 1e-3), (0.0, 1e-3), (5e-4, -1e-3)], ids=["mixed", "along", "flip"]
)
def test_constant_rtn_thrust_matches_an_independent_polar_integration(a_r, a_t):
    # A slightly eccentric equatorial start, so r_dot != 0 and along-track != velocity.
    y0 = [REF.radius_m + 3e3, 0.3, 12.0, REF.mean_motion_rad_s * 1.001]
    dt_s = HCW_STEP_S
    sol = solve_ivp(polar_rhs(a_r, a_t), (0.0, dt_s), y0, method="DOP853", rtol=1e-13, atol=1e-9)
    assert sol.success
    expected = polar_to_eci(*sol.y[:, -1])
    got, _ = propagate(polar_to_eci(*y0)[None], dt_s, MU, np.array([[a_r, a_t, 0.0]]))
    position_error_m = np.linalg.norm(got[0, :3] - expected[:3])
    velocity_error_m_s = np.linalg.norm(got[0, 3:] - expected[3:])
    # The thrust must matter: the same coast without it ends far away.
    coast, _ = propagate(polar_to_eci(*y0)[None], dt_s, MU)
    thrust_effect_m = np.linalg.norm(got[0, :3] - coast[0, :3])
    assert thrust_effect_m > 10.0, f"thrust moved the satellite only {thrust_effect_m} m"
    assert position_error_m < 1.0, (
        f"plant is {position_error_m} m from the polar solution after {dt_s} s (> 1 m)"
    )
    assert velocity_error_m_s < 1e-3, (
        f"plant velocity is {velocity_error_m_s} m/s from the polar solution (> 1 mm/s)"
    )


@pytest.mark.parametrize(
    "accel_rtn",
    [[0.0, 1e-4, 0.0], [0.0, -1e-4, 0.0], [1e-4, 0.0, 0.0], [0.0, 0.0, 1e-4], [3e-5, -6e-5, 4e-5]],
    ids=["along", "retro", "radial", "normal", "mixed"],
)
def test_small_thrust_over_one_step_agrees_with_the_linear_cylindrical_hcw_model(accel_rtn):
    """Checks the controller model's sign conventions against the plant."""
    x0 = np.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0])  # on the reference orbit, 1 rad ahead
    u = np.array(accel_rtn)
    plant = Plant(REF, HCW_STEP_S, [0], cylindrical_to_eci(x0[None], 0.0, REF))
    plant.advance(u[None])
    got = plant.cylindrical()[0]
    a_d, b_d = discrete_hcw(REF.radius_m, REF.mean_motion_rad_s, HCW_STEP_S)
    expected = a_d @ x0 + b_d @ u
    delta_expected = expected - x0
    delta_got = got - x0
    delta_got[1] = wrapped(delta_got[1])
    # Linearization error is O(displacement / R) ~ 1e-6 relative; allow 1e-3 of the
    # displacement, plus an integrator floor of 1 mm and 1 um/s (along-track: / R).
    radius = REF.radius_m
    floor = np.array([1e-3, 1e-3 / radius, 1e-3, 1e-6, 1e-6 / radius, 1e-6])
    units = ["m", "rad", "m", "m/s", "rad/s", "m/s"]
    names = ["rho", "theta", "z", "rho_dot", "theta_dot", "z_dot"]
    tolerance = 1e-3 * np.abs(delta_expected) + floor
    errors = np.abs(delta_got - delta_expected)
    for k in range(6):
        assert errors[k] <= tolerance[k], (
            f"{names[k]}: plant moved {delta_got[k]:.6e} {units[k]}, HCW predicts "
            f"{delta_expected[k]:.6e} {units[k]}; off by {errors[k]:.3e} > {tolerance[k]:.3e}"
        )
    # A sign error would double the error, so also demand the same sign of each motion.
    moved = np.abs(delta_expected) > 10 * floor
    assert np.any(moved)
    assert np.all(np.sign(delta_got[moved]) == np.sign(delta_expected[moved]))


def test_satellite_on_the_reference_orbit_stays_at_its_slot_without_thrust():
    theta0 = np.array([0.0, 0.5, np.pi, TWO_PI - 1e-3])
    cyl0 = np.zeros((len(theta0), 6))
    cyl0[:, 1] = theta0
    plant = Plant(REF, REF.period_s / 16, [3, 5, 7, 9], cylindrical_to_eci(cyl0, 0.0, REF))
    for step in range(16):
        plant.advance(np.zeros((len(theta0), 3)))
        cyl = plant.cylindrical()
        assert plant.step_index == step + 1
        assert np.all((cyl[:, 1] >= 0.0) & (cyl[:, 1] < TWO_PI))
        rho_m = np.abs(cyl[:, 0]).max()
        z_m = np.abs(cyl[:, 2]).max()
        theta_drift_rad = np.abs(wrapped(cyl[:, 1] - theta0)).max()
        assert rho_m < 1e-3, f"step {step + 1}: rho drifted to {rho_m} m (> 1 mm)"
        assert z_m < 1e-3, f"step {step + 1}: z drifted to {z_m} m (> 1 mm)"
        assert theta_drift_rad < 1e-9, (
            f"step {step + 1}: theta drifted by {theta_drift_rad} rad (> 1e-9 rad)"
        )
        assert np.abs(cyl[:, 3:]).max() < 1e-6, f"step {step + 1}: rates {cyl[:, 3:]} not ~0"


def test_plant_handles_zero_satellites():
    state = ring_initial_state(0, REF)
    assert state.shape == (0, 6)
    plant = Plant(REF, 10.0, [], state)
    plant.advance(np.zeros((0, 3)))
    assert plant.state_eci.shape == (0, 6)
    assert plant.cylindrical().shape == (0, 6)
    assert plant.step_index == 1
    assert plant.t_s == 10.0
    assert plant.sensing_from(plant.cylindrical(), 2) == {}
    new, nfev = propagate(np.zeros((0, 6)), 10.0, MU, None)
    assert new.shape == (0, 6) and nfev == 0


def test_explicit_zero_thrust_equals_no_thrust():
    start = ring_with_eccentric_satellite()
    a, _ = propagate(start, 600.0, MU, np.zeros((len(start), 3)))
    b, _ = propagate(start, 600.0, MU, None)
    np.testing.assert_array_equal(a, b)


def test_looser_integrator_settings_are_honoured():
    start = kepler_state(**ECCENTRIC_ELEMENTS)[None]
    _, nfev_tight = propagate(start, 1000.0, MU)
    _, nfev_loose = propagate(start, 1000.0, MU, None, IntegratorSettings(rtol=1e-6, atol=1e-3))
    assert nfev_loose < nfev_tight


@st.composite
def rings(draw, min_size=0):
    count = draw(st.integers(min_value=min_size, max_value=12))
    ids = draw(st.lists(st.integers(0, 1000), min_size=count, max_size=count, unique=True))
    thetas = draw(
        st.lists(
            st.floats(0.0, TWO_PI, exclude_max=True, allow_nan=False),
            min_size=count,
            max_size=count,
        )
    )
    per_side = draw(st.integers(min_value=0, max_value=7))
    return ids, np.array(thetas, dtype=float), per_side


@settings(max_examples=100, deadline=None)
@given(rings())
def test_sensed_sets_never_hold_self_or_duplicates_and_have_the_right_size(ring):
    ids, thetas, per_side = ring
    sensed = sensed_sets(ids, thetas, per_side)
    assert set(sensed) == set(ids)
    for sat, seen in sensed.items():
        assert sat not in seen
        assert len(set(seen)) == len(seen)
        assert set(seen) <= set(ids)
        assert len(seen) == min(2 * per_side, len(ids) - 1)


@settings(max_examples=100, deadline=None)
@given(rings(min_size=1))
def test_sensed_sets_are_the_nearest_in_ring_order_and_symmetric_for_large_rings(ring):
    ids, thetas, per_side = ring
    count = len(ids)
    sensed = sensed_sets(ids, thetas, per_side)
    order = np.argsort(thetas, kind="stable")
    ring_ids = [ids[k] for k in order]
    if count > 2 * per_side:
        for pos, sat in enumerate(ring_ids):
            nearest = {ring_ids[(pos + s) % count] for s in range(-per_side, per_side + 1) if s}
            assert set(sensed[sat]) == nearest
        for i in ids:
            for j in ids:
                assert (j in sensed[i]) == (i in sensed[j])
    else:
        for sat in ids:
            assert set(sensed[sat]) == set(ids) - {sat}


@settings(max_examples=100, deadline=None)
@given(
    st.lists(
        st.floats(0.0, TWO_PI, exclude_max=True, allow_nan=False),
        min_size=2,
        max_size=12,
        unique=True,
    ),
    st.integers(min_value=1, max_value=4),
)
def test_the_last_satellite_in_the_ring_sees_the_first_as_ahead(thetas, per_side):
    ids = [10 * k + 1 for k in range(len(thetas))]
    thetas = np.array(thetas)
    last = ids[int(np.argmax(thetas))]
    first = ids[int(np.argmin(thetas))]
    sensed = sensed_sets(ids, thetas, per_side)
    assert sensed[last][0] == first  # the nearest ahead comes first
    assert last in sensed[first]
    if len(ids) > 2:
        assert sensed[first][1] == last  # and the nearest behind second


def test_sensed_sets_follow_the_ring_across_zero_angle():
    # Angles listed out of order: 6.2 rad is just behind 0.05 rad across the wrap.
    ids = [1, 2, 3, 4, 5]
    thetas = np.array([3.0, 6.2, 0.05, 1.5, 4.5])
    sensed = sensed_sets(ids, thetas, 1)
    assert sensed == {3: (4, 2), 4: (1, 3), 1: (5, 4), 5: (2, 1), 2: (3, 5)}
    # Via the plant's cylindrical angles, the same answer.
    cyl = np.zeros((5, 6))
    cyl[:, 1] = thetas
    plant = Plant(REF, 1.0, ids, cylindrical_to_eci(cyl, 0.0, REF))
    assert plant.sensing_from(eci_to_cylindrical(plant.state_eci, 0.0, REF), 1) == sensed
