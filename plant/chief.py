"""The virtual chief of an inclined ring under zonal gravity: the ring's own mean orbit.

No circle is a free orbit of the zonal field off the equator, so the chief is defined by what
a free satellite does on average (docs/FIDELITY.md): it starts on the J2 mean orbit of
semi-major axis a, e = 0 (brahe's Brouwer-Lyddane mean-to-osculating map), flies
``ORBITS`` orbits in the plant's own zonal field, and its mean argument of latitude and mean
node (the same map back, :func:`brouwer_mean_elements`) are fitted with straight lines; a is then
moved so that its mean radius is the chief's R. (Lines through the osculating angles put the
node's rate 0.2 % off the ring's regression at 53 deg: their short-periodic motion leaks into
a fit over a few orbits, and the ring left the chief's plane by 190 m in five hours.) Every
satellite starts on the same mean orbit, at its slot's mean anomaly. What stays is the field's
short-periodic motion, a few hundred metres, which the controllers' HCW model does not know.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from scipy.integrate import solve_ivp

from ringmpc.plant.dynamics import two_body_rhs
from ringmpc.plant.forces import Constants, ForceModel, Perturbations, Spacecraft, brahe_constants
from ringmpc.plant.spec import IntegratorSettings

ORBITS = 6  # fitted over; the short-periodic terms (period T / 2) average out
SAMPLES_PER_ORBIT = 48
PASSES = 3  # a moved to put the mean radius on R: 1 mm after three passes
TIGHT = IntegratorSettings("DOP853", 1e-12, 1e-6)


def mean_orbit_states(
    a_m: float, inclination_rad: float, raan_rad: float, mean_anomaly_rad, mu_m3_s2: float
) -> np.ndarray:
    """(M, 6) ECI states on the J2 mean orbit (a, e = 0, i, raan, omega = 0) at the mean
    anomalies given; velocities rescaled from brahe's GM to ``mu_m3_s2``."""
    import brahe

    radians = brahe.AngleFormat.RADIANS
    method = brahe.MeanElementMethod.BROUWER_LYDDANE
    out = []
    # brahe 1.8's map is wrong for mean anomalies in (pi, 2 pi): their node comes out 0.3 deg
    # off (tests/test_forces.py); the same anomaly in (-pi, pi] maps right
    wrapped = np.angle(np.exp(1j * np.atleast_1d(np.asarray(mean_anomaly_rad, dtype=float))))
    for m in wrapped:
        mean = np.array([a_m, 0.0, inclination_rad, raan_rad, 0.0, float(m)])
        osc = brahe.state_koe_mean_to_osc(mean, method, radians)
        out.append(brahe.state_koe_to_eci(osc, radians))
    states = np.array(out)
    states[:, 3:] *= math.sqrt(mu_m3_s2 / brahe.GM_EARTH)
    return states


def brouwer_mean_elements(state_eci: np.ndarray, mu_m3_s2: float) -> np.ndarray:
    """(M, 6) osculating ECI states -> (M, 6) J2 mean Keplerian elements [a m, e, i, node,
    argument of perigee, mean anomaly] (rad), by brahe's first-order Brouwer-Lyddane map with
    brahe's GM, J2 and radius (velocities rescaled from ``mu_m3_s2``). Its u-dependent error
    (metres) is no matter for the rates fitted over orbits; mean guidance tabulates the
    field's own short-periodic motion instead (plant/mean_states.py)."""
    import brahe

    radians, method = brahe.AngleFormat.RADIANS, brahe.MeanElementMethod.BROUWER_LYDDANE
    scaled = np.array(state_eci, dtype=float).reshape(-1, 6)
    scaled[:, 3:] *= math.sqrt(brahe.GM_EARTH / mu_m3_s2)
    elements = np.atleast_2d(brahe.state_eci_to_koe(scaled, radians))
    # brahe 1.8's map is wrong for angles in (pi, 2 pi) (below): the same angles in (-pi, pi]
    # map right
    elements[:, 3:] = np.angle(np.exp(1j * elements[:, 3:]))
    return np.array([brahe.state_koe_osc_to_mean(osc, method, radians) for osc in elements])


def free_zonal_rhs(mu_m3_s2: float, degree: int, k: Constants | None = None):
    """solve_ivp's right-hand side of one free satellite in the zonal field to ``degree``
    (the chief's fit here, and mean guidance's table, plant/mean_states.py)."""
    model = ForceModel(forces=("zonal",), zonal_degree=degree)
    field = Perturbations(model, Spacecraft((1.0,), (0.0,), (0.0,), (0.0,), (0.0,)), mu_m3_s2, k)
    return two_body_rhs(mu_m3_s2, None, field.accel)


def _fly(a_m, inclination_rad, mu, degree, k: Constants):
    """Mean node, mean argument of latitude (both unwrapped) and osculating radius samples of
    one free satellite, and times."""
    period = 2.0 * math.pi * math.sqrt(a_m**3 / mu)
    t = np.linspace(0.0, ORBITS * period, ORBITS * SAMPLES_PER_ORBIT + 1)
    x0 = mean_orbit_states(a_m, inclination_rad, 0.0, 0.0, mu)[0]
    rhs = free_zonal_rhs(mu, degree, k)
    sol = solve_ivp(rhs, (0.0, t[-1]), x0, method=TIGHT.method, t_eval=t,
                    rtol=TIGHT.rtol, atol=TIGHT.atol)  # fmt: skip
    mean = brouwer_mean_elements(sol.y.T, mu)
    node, lat = mean[:, 3], mean[:, 4] + mean[:, 5]
    radius = np.linalg.norm(sol.y[:3], axis=0)
    return t, np.unwrap(node), np.unwrap(np.angle(np.exp(1j * lat))), radius


@lru_cache(maxsize=32)
def zonal_mean_chief(
    radius_m: float, inclination_rad: float, mu_m3_s2: float, degree: int
) -> tuple[float, float, float]:
    """(mean semi-major axis m, u rate rad/s, node rate rad/s) of the ring's mean orbit whose
    mean radius is ``radius_m``."""
    k = brahe_constants()
    a = radius_m
    for _ in range(PASSES):
        t, node, lat, radius = _fly(a, inclination_rad, mu_m3_s2, degree, k)
        a += radius_m - float(np.mean(radius[:-1]))  # whole orbits: the last sample repeats
    u_rate, node_rate = np.polyfit(t, lat, 1)[0], np.polyfit(t, node, 1)[0]
    return a, float(u_rate), float(node_rate)
