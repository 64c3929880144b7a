"""ECI <-> cylindrical relative coordinates, the local RTN frames and the orbit-plane rotation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from ringmpc.plant.frames import cylindrical_to_eci, eci_to_cylindrical, rtn_basis, rtn_to_eci
from ringmpc.plant.orbit import ReferenceOrbit

TWO_PI = 2.0 * np.pi
BASE = ReferenceOrbit()
N_RAD_S = BASE.mean_motion_rad_s
V_CIRC_M_S = np.sqrt(BASE.mu_m3_s2 / BASE.radius_m)

FAST = settings(max_examples=100, deadline=None)


def finite(lo: float, hi: float, **kwargs):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False, **kwargs)


inclinations = finite(0.0, np.pi)
raans = finite(0.0, TWO_PI, exclude_max=True)
times = finite(0.0, 1e5)


@st.composite
def reference_orbits(draw) -> ReferenceOrbit:
    return ReferenceOrbit(inclination_rad=draw(inclinations), raan_rad=draw(raans))


@st.composite
def cylindrical_states(draw) -> np.ndarray:
    count = draw(st.integers(min_value=1, max_value=4))
    rows = []
    for _ in range(count):
        rows.append(
            [
                draw(finite(-50e3, 50e3)),  # rho, m
                draw(finite(0.0, TWO_PI, exclude_max=True)),  # theta, rad
                draw(finite(-20e3, 20e3)),  # z, m
                draw(finite(-100.0, 100.0)),  # rho_dot, m/s
                draw(finite(-2e-5, 2e-5)),  # theta_dot, rad/s (|R theta_dot| <~ 140 m/s)
                draw(finite(-100.0, 100.0)),  # z_dot, m/s
            ]
        )
    return np.array(rows)


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@FAST
@given(cylindrical_states(), times, reference_orbits())
def test_cylindrical_to_eci_and_back_is_the_identity(cyl, t_s, ref):
    back = eci_to_cylindrical(cylindrical_to_eci(cyl, t_s, ref), t_s, ref)
    assert back.shape == cyl.shape
    theta_err = np.abs(np.remainder(back[:, 1] - cyl[:, 1] + np.pi, TWO_PI) - np.pi)
    assert theta_err.max() < 1e-12, f"theta off by {theta_err} rad (> 1e-12 rad)"
    length_err = np.abs(back[:, [0, 2]] - cyl[:, [0, 2]])
    assert length_err.max() < 1e-6, f"rho/z off by {length_err} m (> 1e-6 m)"
    # Rates: 1e-9 relative, on the scale of the rate itself or of the orbit (v_circ, n).
    rate_err = np.abs(back[:, 3:] - cyl[:, 3:])
    scale = np.maximum(np.abs(cyl[:, 3:]), [V_CIRC_M_S, N_RAD_S, V_CIRC_M_S])
    assert np.all(rate_err <= 1e-9 * scale), (
        f"rates off by {rate_err} (m/s, rad/s, m/s), > 1e-9 of {scale}"
    )


@FAST
@given(finite(-1e-3, 1e-3), times, reference_orbits())
@example(-1e-17, 0.0, BASE)  # a hair behind the chief: remainder(-1e-17, 2 pi) == 2 pi
def test_theta_lies_in_zero_to_two_pi_also_just_behind_the_chief(offset_rad, t_s, ref):
    """The documented range is [0, 2 pi): a satellite just behind the chief is near 2 pi."""
    cyl = np.zeros((1, 6))
    cyl[0, 1] = offset_rad  # may be negative: cylindrical_to_eci takes any angle
    theta = eci_to_cylindrical(cylindrical_to_eci(cyl, t_s, ref), t_s, ref)[0, 1]
    assert 0.0 <= theta < TWO_PI, f"theta = {theta!r} rad is outside [0, 2 pi)"


@st.composite
def leo_states_in_plane_coordinates(draw) -> np.ndarray:
    """ECI-like states in the reference plane's coordinates, within 60 deg of the plane."""
    count = draw(st.integers(min_value=1, max_value=4))
    rows = []
    for _ in range(count):
        radius = draw(finite(6.5e6, 7.5e6))
        lon = draw(finite(-np.pi, np.pi))
        lat = draw(finite(-np.pi / 3, np.pi / 3))
        velocity = [draw(finite(-8e3, 8e3)) for _ in range(3)]
        position = radius * np.array(
            [np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)]
        )
        rows.append(np.concatenate([position, velocity]))
    return np.array(rows)


@FAST
@given(leo_states_in_plane_coordinates(), times, reference_orbits())
def test_eci_to_cylindrical_and_back_is_the_identity(plane_states, t_s, ref):
    c = ref.plane_to_eci
    eci = np.hstack([plane_states[:, :3] @ c.T, plane_states[:, 3:] @ c.T])
    back = cylindrical_to_eci(eci_to_cylindrical(eci, t_s, ref), t_s, ref)
    pos_err = np.linalg.norm(back[:, :3] - eci[:, :3], axis=1)
    assert pos_err.max() < 1e-6, f"position off by {pos_err} m (> 1e-6 m)"
    vel_err = np.linalg.norm(back[:, 3:] - eci[:, 3:], axis=1)
    speed_scale = np.maximum(np.linalg.norm(eci[:, 3:], axis=1), 1.0)
    assert np.all(vel_err <= 1e-9 * speed_scale + 1e-12), (
        f"velocity off by {vel_err} m/s (> 1e-9 of {speed_scale} m/s)"
    )


@FAST
@given(times, reference_orbits())
def test_the_chief_maps_to_a_circular_orbit_at_argument_of_latitude_n_t(t_s, ref):
    chief = cylindrical_to_eci(np.zeros((1, 6)), t_s, ref)[0]
    r, v = chief[:3], chief[3:]
    radius, speed = ref.radius_m, np.sqrt(ref.mu_m3_s2 / ref.radius_m)
    assert np.linalg.norm(r) == pytest.approx(radius, abs=1e-6), "chief radius != R (1 um)"
    assert np.linalg.norm(v) == pytest.approx(speed, abs=1e-9), "chief speed != sqrt(mu/R)"
    u = ref.mean_motion_rad_s * t_s
    node, in_plane, normal = ref.plane_to_eci.T
    np.testing.assert_allclose(
        r, radius * (np.cos(u) * node + np.sin(u) * in_plane), rtol=0, atol=1e-6
    )  # m
    np.testing.assert_allclose(
        v, speed * (-np.sin(u) * node + np.cos(u) * in_plane), rtol=0, atol=1e-9
    )  # m/s
    # Prograde about the orbit normal, and the cylindrical state of the chief is all zeros.
    np.testing.assert_allclose(unit(np.cross(r, v)), normal, atol=1e-12)
    cyl = eci_to_cylindrical(chief[None], t_s, ref)[0]
    assert abs(cyl[0]) < 1e-6 and abs(cyl[2]) < 1e-6, f"chief rho, z = {cyl[[0, 2]]} m"
    assert min(cyl[1], TWO_PI - cyl[1]) < 1e-12, f"chief theta = {cyl[1]} rad"
    assert np.abs(cyl[3:] * [1.0, radius, 1.0]).max() < 1e-9, f"chief rates = {cyl[3:]}"


def test_chief_is_at_the_ascending_node_at_time_zero_and_a_quarter_orbit_later_at_90_deg():
    ref = ReferenceOrbit(inclination_rad=0.9, raan_rad=2.0)
    at_zero = cylindrical_to_eci(np.zeros((1, 6)), 0.0, ref)[0]
    np.testing.assert_allclose(at_zero[:3], ref.radius_m * ref.plane_to_eci[:, 0], atol=1e-6)
    assert abs(at_zero[2]) < 1e-6 and at_zero[5] > 0.0  # crossing the equator northwards
    quarter = cylindrical_to_eci(np.zeros((1, 6)), ref.period_s / 4, ref)[0]
    np.testing.assert_allclose(quarter[:3], ref.radius_m * ref.plane_to_eci[:, 1], atol=1e-6)


def test_theta_is_the_angle_ahead_of_the_chief_and_wraps_into_zero_two_pi():
    ref = BASE
    t_s = 1234.5
    chief_phase = ref.mean_motion_rad_s * t_s
    ahead, behind = 0.01, -0.01
    states = np.zeros((2, 6))
    for k, offset in enumerate((ahead, behind)):
        u = chief_phase + offset
        states[k, :3] = ref.radius_m * np.array([np.cos(u), np.sin(u), 0.0])
        states[k, 3:] = V_CIRC_M_S * np.array([-np.sin(u), np.cos(u), 0.0])
    cyl = eci_to_cylindrical(states, t_s, ref)
    assert cyl[0, 1] == pytest.approx(0.01, abs=1e-12)
    assert cyl[1, 1] == pytest.approx(TWO_PI - 0.01, abs=1e-12)
    np.testing.assert_allclose(cyl[:, [0, 2, 3, 4, 5]], 0.0, atol=1e-6)


@st.composite
def position_velocity_pairs(draw):
    """(r, v), each (M, 3), near LEO with v well away from parallel to r."""
    count = draw(st.integers(min_value=1, max_value=5))
    r = np.array([[draw(finite(-7.5e6, 7.5e6)) for _ in range(3)] for _ in range(count)])
    v = np.array([[draw(finite(-8e3, 8e3)) for _ in range(3)] for _ in range(count)])
    r_norm = np.linalg.norm(r, axis=1)
    v_norm = np.linalg.norm(v, axis=1)
    h_norm = np.linalg.norm(np.cross(r, v), axis=1)
    assume(np.all(r_norm > 1e5) and np.all(v_norm > 1.0))
    assume(np.all(h_norm > 1e-3 * r_norm * v_norm))
    return r, v


@FAST
@given(position_velocity_pairs())
def test_rtn_basis_is_orthonormal_right_handed_and_aligned_with_r_and_h(pair):
    r, v = pair
    radial, along, normal = rtn_basis(r, v)
    basis = np.stack([radial, along, normal], axis=1)  # (M, 3 rows, 3)
    np.testing.assert_allclose(
        basis @ basis.transpose(0, 2, 1), np.broadcast_to(np.eye(3), basis.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(basis), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.cross(radial, along), normal, atol=1e-12)
    np.testing.assert_allclose(radial, unit(r), atol=1e-12)
    np.testing.assert_allclose(normal, unit(np.cross(r, v)), atol=1e-12)
    # Along-track is the in-plane normal to radial on the side the satellite is moving.
    assert np.all(np.einsum("ij,ij->i", along, v) > 0.0)
    np.testing.assert_allclose(np.einsum("ij,ij->i", along, r), 0.0, atol=1e-12 * 7.5e6)


@FAST
@given(position_velocity_pairs(), st.data())
def test_rtn_to_eci_preserves_the_norm_and_maps_unit_axes_to_the_basis(pair, data):
    r, v = pair
    accel = np.array([[data.draw(finite(-1e-2, 1e-2)) for _ in range(3)] for _ in range(len(r))])
    out = rtn_to_eci(accel, r, v)
    assert out.shape == accel.shape
    np.testing.assert_allclose(
        np.linalg.norm(out, axis=1), np.linalg.norm(accel, axis=1), rtol=1e-12, atol=1e-18
    )  # m/s^2
    radial, along, normal = rtn_basis(r, v)
    for k, axis in enumerate((radial, along, normal)):
        e_k = np.zeros_like(accel)
        e_k[:, k] = 1.0
        np.testing.assert_allclose(rtn_to_eci(e_k, r, v), axis, atol=1e-15)


@FAST
@given(inclinations, raans)
def test_plane_to_eci_is_a_proper_rotation(inclination, raan):
    c = ReferenceOrbit(inclination_rad=inclination, raan_rad=raan).plane_to_eci
    assert c.shape == (3, 3)
    np.testing.assert_allclose(c.T @ c, np.eye(3), atol=1e-14)
    assert np.linalg.det(c) == pytest.approx(1.0, abs=1e-14)
    # The node direction lies in the equator at longitude RAAN; the normal is tilted by i.
    np.testing.assert_allclose(c[:, 0], [np.cos(raan), np.sin(raan), 0.0], atol=1e-15)
    assert c[2, 2] == pytest.approx(np.cos(inclination), abs=1e-15)


def test_plane_to_eci_is_the_identity_for_an_equatorial_orbit_with_zero_raan():
    np.testing.assert_array_equal(BASE.plane_to_eci, np.eye(3))
