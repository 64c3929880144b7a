"""The plant's fast right-hand side against the textbook one built from the RTN basis."""

from __future__ import annotations

import numpy as np

from ringmpc.plant.dynamics import two_body_rhs
from ringmpc.plant.frames import rtn_to_eci
from ringmpc.plant.orbit import ReferenceOrbit
from ringmpc.plant.world import ring_initial_state


def test_fast_rhs_equals_gravity_plus_thrust_rotated_from_rtn(rng):
    ref = ReferenceOrbit(inclination_rad=0.7, raan_rad=0.3)
    x = ring_initial_state(35, ref)
    x[:, 3:] *= 1.01
    x[:, :3] += rng.normal(size=(35, 3)) * 1e4
    accel = rng.uniform(-1e-3, 1e-3, (35, 3))
    got = two_body_rhs(ref.mu_m3_s2, accel)(0.0, x.ravel()).reshape(-1, 6)
    r, v = x[:, :3], x[:, 3:]
    gravity = -ref.mu_m3_s2 * r / np.linalg.norm(r, axis=1, keepdims=True) ** 3
    np.testing.assert_array_equal(got[:, :3], v)
    np.testing.assert_allclose(got[:, 3:], gravity + rtn_to_eci(accel, r, v), rtol=0, atol=1e-13)
    coast = two_body_rhs(ref.mu_m3_s2, None)(0.0, x.ravel()).reshape(-1, 6)
    np.testing.assert_allclose(coast[:, 3:], gravity, rtol=1e-15)


def test_the_rhs_cross_product_is_numpys_bit_for_bit(rng):
    from ringmpc.plant.dynamics import _cross

    a, b = rng.normal(size=(200, 3)) * 7e6, rng.normal(size=(200, 3)) * 7e3
    np.testing.assert_array_equal(_cross(a, b), np.cross(a, b))
