"""Mean guidance: the mean states an inclined ring's controllers are told under zonal gravity.

The zonal field moves each satellite by kilometres twice an orbit (its short-periodic motion),
differently at different arguments of latitude u; fought, that motion costs 4x the delta-v
(docs/FIDELITY.md). The controllers are told mean states instead.

The short-periodic motion is tabulated once an orbit, not averaged per satellite: the chief
is flown free in the plant's zonal field (from its start, plant/chief.py) orbit after orbit,
and each orbit's osculating elements are fitted with a mean, a drift and a Fourier series in
u. The field is axisymmetric and the satellites stay within kilometres of that orbit, so the
series is every satellite's short-periodic motion to second order, in every plane of a shell
(the elements are in the node frame). A satellite's mean elements are its osculating ones less
the series at its u: unlike a first-order Brouwer-Lyddane map they carry no u-dependent error,
and two satellites on one mean orbit read the same wherever they are along it.

They are told relative to the chief's mean orbit: the eccentricity vector less the chief's
(J3 freezes a common one near 9e-4, which is no spacing error), then the cylindrical state in
the chief's mean plane. rho is the distance from the Earth's centre less R, not the radius of
the projection on that plane: re-spacing leaves the nodes up to 2.5 km apart (J2's node rate
depends on a), and the projection would read z^2 / 2r low, a drift the satellite does not have.
"""

from __future__ import annotations

import dataclasses
import math
from functools import lru_cache

import numpy as np
from scipy.integrate import solve_ivp

from ringmpc.plant.elements import keplerian_eci, osculating_elements
from ringmpc.plant.orbit import ReferenceOrbit, plane_matrix

HARMONICS = 8  # of u: J2..J6's short-periodic terms in elements reach 6u
SAMPLES = 96  # an orbit's, fitted: twelve per shortest harmonic


@dataclasses.dataclass(frozen=True)
class Orbit:
    """One orbit's fit of the free chief's elements [a, ex, ey, i, node, lambda]: ``mean``
    (6,) at ``mid_s`` (node and lambda less the reference's node and n t), ``rate`` (6,) per
    s, and the short-periodic series ``cos``, ``sin`` (HARMONICS, 6) in k u, k = 1.."""

    mid_s: float
    mean: np.ndarray
    rate: np.ndarray
    cos: np.ndarray
    sin: np.ndarray

    def chief(self, t_s: float) -> np.ndarray:
        return self.mean + self.rate * (t_s - self.mid_s)

    def short_periodic(self, u_rad: np.ndarray) -> np.ndarray:
        ku = np.multiply.outer(u_rad, np.arange(1, HARMONICS + 1))
        return np.cos(ku) @ self.cos + np.sin(ku) @ self.sin


class FreeChief:
    """The chief of ``ref``'s planes flown free in the zonal field of ``degree``, fitted
    orbit by orbit as the run reaches them (each orbit's fit depends on nothing but ``ref``,
    ``degree`` and its index: runs and swarms see the same)."""

    def __init__(self, ref: ReferenceOrbit, degree: int):
        from ringmpc.plant.chief import TIGHT, free_zonal_rhs, mean_orbit_states

        self.ref, self.period_s = ref, ref.period_s
        self._rhs = free_zonal_rhs(ref.mu_m3_s2, degree)
        self._tight = TIGHT  # the chief's own fit's tolerances
        self._state = mean_orbit_states(ref.mean_sma_m, ref.inclination_rad, ref.raan_rad,
                                        0.0, ref.mu_m3_s2)[0]  # fmt: skip
        self.orbits: list[Orbit] = []

    def orbit(self, t_s: float) -> Orbit:
        """The fit of the orbit ``t_s`` falls in."""
        j = max(0, math.floor(t_s / self.period_s))
        while len(self.orbits) <= j:
            self.orbits.append(self._fly())
        return self.orbits[j]

    def _fly(self) -> Orbit:
        ref, start = self.ref, len(self.orbits) * self.period_s
        t = start + np.linspace(0.0, self.period_s, SAMPLES + 1)
        tight = self._tight
        sol = solve_ivp(self._rhs, (t[0], t[-1]), self._state, method=tight.method, t_eval=t,
                        rtol=tight.rtol, atol=tight.atol)  # fmt: skip
        self._state = sol.y[:, -1]
        el, u = osculating_elements(sol.y[:, :-1].T, ref.mu_m3_s2)
        t = t[:-1]
        for col, origin in ((4, ref.raan_rad + ref.raan_rate_rad_s * t),
                            (5, ref.mean_motion_rad_s * t)):  # fmt: skip
            el[:, col] = np.unwrap(np.angle(np.exp(1j * (el[:, col] - origin))))
        mid = start + self.period_s / 2.0
        ku = np.multiply.outer(u, np.arange(1, HARMONICS + 1))
        design = np.column_stack([np.ones_like(t), t - mid, np.cos(ku), np.sin(ku)])
        coef, *_ = np.linalg.lstsq(design, el, rcond=None)
        return Orbit(mid, coef[0], coef[1], coef[2 : 2 + HARMONICS], coef[2 + HARMONICS :])


@lru_cache(maxsize=8)
def free_chief(ref: ReferenceOrbit, degree: int) -> FreeChief:
    """One free chief for every plane of ``ref``'s shell: the field is axisymmetric."""
    return FreeChief(dataclasses.replace(ref, raan_rad=0.0), degree)


def mean_cylindrical(
    state_eci: np.ndarray, t_s: float, ref: ReferenceOrbit, degree: int, raan_rad=None
) -> np.ndarray:
    """(M, 6) osculating ECI states -> (M, 6) mean cylindrical states relative to the chief
    (``ref`` an inclined ring's zonal reference, ``ref.mean_sma_m`` > 0; ``raan_rad``: each
    row's plane's node at t = 0, ``ref``'s if None)."""
    if ref.mean_sma_m <= 0.0:
        raise ValueError("mean guidance needs an inclined ring's zonal reference (mean_sma_m)")
    fit = free_chief(ref, degree).orbit(t_s)
    el, u = osculating_elements(np.asarray(state_eci, dtype=float), ref.mu_m3_s2)
    el -= fit.short_periodic(u)
    chief = fit.chief(t_s)
    el[:, 1:3] -= chief[1:3]  # the eccentricity relative to the chief's
    kep = keplerian_eci(el, ref.mu_m3_s2)
    node = (ref.raan_rad if raan_rad is None else np.asarray(raan_rad)) + chief[4]
    frame = np.broadcast_to(
        plane_matrix(chief[3], node + ref.raan_rate_rad_s * t_s), (len(kep), 3, 3)
    )
    return relative_cylindrical(kep, frame, ref.mean_motion_rad_s * t_s + chief[5], chief[0],
                                ref)  # fmt: skip


def relative_cylindrical(kep, frame, chief_lat_rad, chief_sma_m, ref) -> np.ndarray:
    """(M, 6) Keplerian ECI states -> (M, 6) cylindrical states in the chief's mean plane
    (``frame`` (M, 3, 3) its axes per row) less the chief's circular orbit (at argument of
    latitude ``chief_lat_rad``, semi-major axis ``chief_sma_m``): rho and rho_dot of the
    distance |r|, theta_dot the own angular rate |r x v| / r^2."""
    r, v = kep[:, :3], kep[:, 3:]
    rp = np.einsum("mji,mj->mi", frame, r)
    vp = np.einsum("mji,mj->mi", frame, v)
    rn = np.linalg.norm(r, axis=1)
    out = np.empty_like(kep)
    out[:, 0] = rn - chief_sma_m
    out[:, 1] = np.remainder(np.arctan2(rp[:, 1], rp[:, 0]) - chief_lat_rad, 2.0 * np.pi)
    out[:, 1] = np.where(out[:, 1] >= 2.0 * np.pi, 0.0, out[:, 1])
    out[:, 2] = rp[:, 2]
    out[:, 3] = np.einsum("ij,ij->i", r, v) / rn
    chief_rate = math.sqrt(ref.mu_m3_s2 / chief_sma_m**3)
    out[:, 4] = np.linalg.norm(np.cross(r, v), axis=1) / rn**2 - chief_rate
    out[:, 5] = vp[:, 2]
    return out
