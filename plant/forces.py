"""Perturbing accelerations on every satellite at once: zonal gravity J2..J6, drag, solar
radiation pressure with Earth's shadow, the Sun and the Moon (docs/FIDELITY.md).

The physics and every constant are brahe's (the library the plant is held to,
tests/test_forces.py): the zonal coefficients and their radius, the Harris-Priester table,
the Sun and Moon ephemerides (called once per evaluation, for all satellites). What is ours is
the vectorization: brahe's functions take one satellite per call, which costs about 15 us per
satellite and evaluation with every force on (benchmarks/bench_plant_forces.py), so the same
formulas are written here once for arrays. ``backend = "brahe"`` (plant/forces_library.py)
calls the library per satellite instead.

Frame: ECI with its z axis taken as Earth's pole (brahe's EARTH_ROTATION_ONLY model): the
zonal field, the atmosphere's rotation and the diurnal bulge are axially symmetric, so no
Earth rotation angle is needed; precession and nutation of the pole (~0.3 deg since J2000)
are left out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

FORCES = ("two-body", "j2", "zonal", "drag", "srp", "sun", "moon")
DENSITY_MODELS = ("exponential", "harris-priester")
SHADOW_MODELS = ("conical", "cylindrical", "off")  # off: SRP always in full sunlight
BACKENDS = ("numpy", "brahe")
MAX_ZONAL_DEGREE = 6


@dataclass(frozen=True)
class ForceModel:
    """What acts on the satellites besides the central body's point mass."""

    forces: tuple[str, ...] = ("two-body",)
    zonal_degree: int = MAX_ZONAL_DEGREE  # with "zonal": J2..J<degree>; "j2" alone is degree 2
    density: str = "harris-priester"
    # exponential atmosphere rho0 exp(-(h - h0) / H), h above a sphere of brahe's R_EARTH;
    # defaults: the 500 km row of Vallado's table (Fundamentals of Astrodynamics, 4th ed.)
    exp_density_kg_m3: float = 6.967e-13
    exp_base_altitude_m: float = 500e3
    exp_scale_height_m: float = 63.822e3
    shadow: str = "conical"
    epoch_utc: str = "2024-03-20T12:00:00Z"  # t = 0 of the run (the Sun and Moon need it)
    backend: str = "numpy"

    @property
    def degree(self) -> int:
        """Highest zonal degree in the field; 0 without zonal terms."""
        if "zonal" in self.forces:
            return self.zonal_degree
        return 2 if "j2" in self.forces else 0

    @property
    def perturbed(self) -> bool:
        return any(f != "two-body" for f in self.forces)


@dataclass(frozen=True)
class Spacecraft:
    """Per-satellite properties, one entry per plant row (SI: kg, m^2)."""

    mass_kg: tuple[float, ...]
    drag_area_m2: tuple[float, ...]
    drag_coefficient: tuple[float, ...]
    srp_area_m2: tuple[float, ...]
    reflectivity: tuple[float, ...]

    def column(self, name: str) -> np.ndarray:
        return np.asarray(getattr(self, name), dtype=float)


@dataclass(frozen=True, eq=False)
class Constants:
    """brahe's constants, read once (importing brahe costs ~0.2 s: only perturbed plants do)."""

    gm_earth: float
    r_earth_m: float  # the zonal coefficients' and the exponential atmosphere's radius
    j: tuple[float, ...]  # J2..J6
    omega_earth_rad_s: float
    wgs84_a_m: float
    wgs84_f: float
    au_m: float
    p_sun_n_m2: float
    r_sun_m: float
    gm_sun: float
    gm_moon: float
    hp_height_km: np.ndarray = field(repr=False)
    hp_min_g_km3: np.ndarray = field(repr=False)
    hp_max_g_km3: np.ndarray = field(repr=False)

    @cached_property
    def hp_min_slope(self) -> np.ndarray:
        """1 / scale height (1/km) of each section of the minimum-density column (brahe's
        ln(c[i+1] / c[i]) / (h[i] - h[i+1]))."""
        return _hp_slope(self.hp_height_km, self.hp_min_g_km3)

    @cached_property
    def hp_max_slope(self) -> np.ndarray:
        return _hp_slope(self.hp_height_km, self.hp_max_g_km3)


def _hp_slope(height_km: np.ndarray, density: np.ndarray) -> np.ndarray:
    return np.log(density[1:] / density[:-1]) / (height_km[:-1] - height_km[1:])


def brahe_constants() -> Constants:
    import brahe

    from plant.harris_priester import HP_HEIGHT_KM, HP_MAX_G_KM3, HP_MIN_G_KM3

    c = brahe.constants
    return Constants(
        gm_earth=c.GM_EARTH,
        r_earth_m=c.R_EARTH,
        j=(c.J2_EARTH, c.J3_EARTH, c.J4_EARTH, c.J5_EARTH, c.J6_EARTH),
        omega_earth_rad_s=c.OMEGA_EARTH,
        wgs84_a_m=c.WGS84_A,
        wgs84_f=c.WGS84_F,
        au_m=c.AU,
        p_sun_n_m2=c.P_SUN,
        r_sun_m=c.R_SUN,
        gm_sun=c.GM_SUN,
        gm_moon=c.GM_MOON,
        hp_height_km=HP_HEIGHT_KM,
        hp_min_g_km3=HP_MIN_G_KM3,
        hp_max_g_km3=HP_MAX_G_KM3,
    )


# The force formulas, each for arrays of satellites (r, v: (M, 3) ECI) --------------------


def _legendre_tables(degree: int) -> tuple[np.ndarray, np.ndarray]:
    """Coefficients of P_n(s) and P_n'(s) in powers s^0..s^degree, one column per n = 2..degree
    (Bonnet's recursion on the coefficient vectors, done once)."""
    p = [np.eye(degree + 1)[0], np.eye(degree + 1)[1]]  # P_0 = 1, P_1 = s
    for n in range(1, degree):
        p.append(((2 * n + 1) * np.roll(p[n], 1) - n * p[n - 1]) / (n + 1))
    power = np.arange(degree + 1)
    dp = [np.append(q[1:] * power[1:], 0.0) for q in p]
    return np.column_stack(p[2:]), np.column_stack(dp[2:])


_LEGENDRE = {d: _legendre_tables(d) for d in range(2, MAX_ZONAL_DEGREE + 1)}


def zonal_accel(r: np.ndarray, mu_m3_s2: float, degree: int, k: Constants) -> np.ndarray:
    """The zonal terms J2..J<degree> (not the point mass): the gradient of
    -mu J_n R^n P_n(z / r) / r^(n + 1), all degrees at once as small matrix products."""
    r_norm = np.sqrt(np.einsum("ij,ij->i", r, r))
    s = r[:, 2] / r_norm
    p_table, dp_table = _LEGENDRE[degree]
    powers = s[:, None] ** np.arange(degree + 1)
    p, dp = powers @ p_table, powers @ dp_table  # (M, degree - 1): P_n(s), P_n'(s)
    m = np.arange(2, degree + 1)
    coef = (
        (mu_m3_s2 / r_norm**2)[:, None]
        * np.asarray(k.j[: degree - 1])
        * ((k.r_earth_m / r_norm)[:, None] ** m)
    )
    radial = np.einsum("ij,ij->i", coef, (m + 1) * p + s[:, None] * dp)
    out = r * (radial / r_norm)[:, None]
    out[:, 2] -= np.einsum("ij,ij->i", coef, dp)
    return out


def geodetic_height_m(r: np.ndarray, k: Constants) -> np.ndarray:
    """Height above the WGS-84 ellipsoid by Bowring's formula (1976), one pass: 3e-9 m from
    brahe's at 150..950 km (tests/test_forces.py)."""
    a, f = k.wgs84_a_m, k.wgs84_f
    b, e2 = a * (1.0 - f), f * (2.0 - f)
    p, z = np.hypot(r[:, 0], r[:, 1]), r[:, 2]
    beta = np.arctan2(z * a, p * b)  # the parametric latitude's first guess
    phi = np.arctan2(z + (a * a - b * b) / b * np.sin(beta) ** 3, p - e2 * a * np.cos(beta) ** 3)
    sin_phi, cos_phi = np.sin(phi), np.cos(phi)
    n = a / np.sqrt(1.0 - e2 * sin_phi * sin_phi)
    return p * cos_phi + z * sin_phi - a * a / n  # well conditioned at every latitude


def harris_priester_density(r: np.ndarray, r_sun: np.ndarray, k: Constants) -> np.ndarray:
    """Harris-Priester density in kg/m^3 (0 outside 100..1000 km), brahe's table and lag."""
    h_km = geodetic_height_m(r, k) / 1e3
    hh, cmin, cmax = k.hp_height_km, k.hp_min_g_km3, k.hp_max_g_km3
    i = np.clip(np.searchsorted(hh, h_km, side="right") - 1, 0, hh.size - 2)
    ra, dec = math.atan2(r_sun[1], r_sun[0]), math.atan2(r_sun[2], math.hypot(*r_sun[:2]))
    lag = 0.523599  # the bulge's apex trails the Sun by 30 deg in right ascension (brahe's)
    apex = np.array([math.cos(dec) * math.cos(ra + lag), math.cos(dec) * math.sin(ra + lag)])
    apex = np.append(apex, math.sin(dec))
    c_psi2 = 0.5 + 0.5 * (r @ apex) / np.sqrt(np.einsum("ij,ij->i", r, r))
    below = hh[i] - h_km  # km, <= 0: the exponential interpolation within section i
    d_min = cmin[i] * np.exp(below * k.hp_min_slope[i])
    d_max = cmax[i] * np.exp(below * k.hp_max_slope[i])
    density = (d_min + (d_max - d_min) * c_psi2**3) * 1e-12  # g/km^3 -> kg/m^3
    return np.where((h_km > 100.0) & (h_km < 1000.0), density, 0.0)


def exponential_density(r: np.ndarray, model: ForceModel, k: Constants) -> np.ndarray:
    h = np.sqrt(np.einsum("ij,ij->i", r, r)) - k.r_earth_m
    above_base_m = h - model.exp_base_altitude_m
    return model.exp_density_kg_m3 * np.exp(-above_base_m / model.exp_scale_height_m)


def drag_accel(r, v, density, ballistic_m2_kg, k: Constants) -> np.ndarray:
    """-1/2 rho Cd A/m |v_rel| v_rel, the air turning with the Earth; ``ballistic`` = Cd A/m."""
    w = k.omega_earth_rad_s
    v_rel = v + w * np.column_stack([r[:, 1], -r[:, 0], np.zeros(len(r))])
    speed = np.sqrt(np.einsum("ij,ij->i", v_rel, v_rel))
    return v_rel * (-0.5 * density * ballistic_m2_kg * speed)[:, None]


def illumination(r: np.ndarray, r_sun: np.ndarray, shadow: str, k: Constants) -> np.ndarray:
    """Fraction of the Sun's disc seen (1 lit, 0 umbra), Earth the occulter."""
    if shadow == "off":
        return np.ones(len(r))
    if shadow == "cylindrical":
        e_sun = r_sun / np.linalg.norm(r_sun)
        along = r @ e_sun
        across = np.linalg.norm(r - along[:, None] * e_sun, axis=1)
        return np.where((along >= 1.0) | (across > k.r_earth_m), 1.0, 0.0)
    to_sun = r_sun - r
    d_sun = np.sqrt(np.einsum("ij,ij->i", to_sun, to_sun))
    r_norm = np.sqrt(np.einsum("ij,ij->i", r, r))
    a = np.arcsin(k.r_sun_m / d_sun)  # the Sun's apparent radius
    b = np.arcsin(k.r_earth_m / r_norm)  # the Earth's
    c = np.arccos(np.clip(-np.einsum("ij,ij->i", r, to_sun) / (r_norm * d_sun), -1.0, 1.0))
    lit = np.where(c >= a + b, 1.0, 0.0)
    partial = np.flatnonzero((np.abs(a - b) < c) & (c < a + b))
    if partial.size:  # the overlap of the two discs, for the few in the penumbra
        a, b, c = a[partial], b[partial], c[partial]
        x = (c * c + a * a - b * b) / (2.0 * c)
        y = np.sqrt(a * a - x * x)
        area = a * a * np.arccos(x / a) + b * b * np.arccos((c - x) / b) - c * y
        lit[partial] = 1.0 - area / (np.pi * a * a)
    return lit


def srp_accel(r, r_sun, lit, cr_area_m2_kg, k: Constants) -> np.ndarray:
    """Cannonball solar pressure, scaled to the Sun's distance, times the lit fraction."""
    d = r - r_sun
    d3 = np.einsum("ij,ij->i", d, d) ** 1.5
    return d * (lit * cr_area_m2_kg * k.p_sun_n_m2 * k.au_m**2 / d3)[:, None]


def third_body_accel(r: np.ndarray, r_body: np.ndarray, gm: float) -> np.ndarray:
    """The body's pull on the satellite minus its pull on the Earth (the indirect term)."""
    d = r - r_body
    d3 = np.einsum("ij,ij->i", d, d) ** 1.5
    return -gm * (d / d3[:, None] + r_body / np.linalg.norm(r_body) ** 3)


# All of them, for the plant --------------------------------------------------------------


class Perturbations:
    """accel(t_s, r, v) -> (M, 3) ECI m/s^2 for the forces of ``model`` (t_s from the epoch)."""

    def __init__(self, model: ForceModel, craft: Spacecraft, mu_m3_s2: float, k=None):
        import brahe

        self.model, self.craft, self.mu = model, craft, mu_m3_s2
        self.k = k or brahe_constants()
        self.epoch = brahe.Epoch(model.epoch_utc)
        self._sun, self._moon = brahe.sun_position, brahe.moon_position
        f = model.forces
        self.drag, self.srp = "drag" in f, "srp" in f
        self.sun, self.moon = "sun" in f, "moon" in f

    @cached_property
    def ballistic_m2_kg(self) -> np.ndarray:
        c = self.craft
        return c.column("drag_coefficient") * c.column("drag_area_m2") / c.column("mass_kg")

    @cached_property
    def cr_area_m2_kg(self) -> np.ndarray:
        c = self.craft
        return c.column("reflectivity") * c.column("srp_area_m2") / c.column("mass_kg")

    def density(self, r: np.ndarray, r_sun: np.ndarray | None) -> np.ndarray:
        if self.model.density == "exponential":
            return exponential_density(r, self.model, self.k)
        return harris_priester_density(r, r_sun, self.k)

    def accel(self, t_s: float, r: np.ndarray, v: np.ndarray) -> np.ndarray:
        m, k = self.model, self.k
        out = zonal_accel(r, self.mu, m.degree, k) if m.degree else np.zeros_like(r)
        needs_sun = self.srp or self.sun or (self.drag and m.density == "harris-priester")
        epc = self.epoch + t_s if needs_sun or self.moon else None
        r_sun = np.asarray(self._sun(epc)) if needs_sun else None
        if self.drag:
            out += drag_accel(r, v, self.density(r, r_sun), self.ballistic_m2_kg, k)
        if self.srp:
            lit = illumination(r, r_sun, m.shadow, k)
            out += srp_accel(r, r_sun, lit, self.cr_area_m2_kg, k)
        if self.sun:
            out += third_body_accel(r, r_sun, k.gm_sun)
        if self.moon:
            out += third_body_accel(r, np.asarray(self._moon(epc)), k.gm_moon)
        return out


def zonal_chief_rates(
    radius_m: float, inclination_rad: float, mu_m3_s2: float, degree: int, k: Constants
) -> tuple[float, float]:
    """(u rate, node rate) in rad/s of the virtual chief on the circle of radius R in the
    zonal field. The frame's turn about the orbit normal, u_dot + node_rate cos i, is the
    rate at which the field's radial pull averaged over the circle holds a satellite on it
    (Schweighart & Sedwick's n sqrt(1 + s) for J2; the exact circular orbit at the equator);
    the node drifts at J2's first-order rate -3/2 n J2 (Re/R)^2 cos i. u is the argument of
    latitude, measured from the drifting node."""
    ci = math.cos(inclination_rad)
    n = math.sqrt(mu_m3_s2 / radius_m**3)
    raan_rate = -1.5 * n * k.j[0] * (k.r_earth_m / radius_m) ** 2 * ci
    pull = mean_radial_pull_s2(radius_m, inclination_rad, mu_m3_s2, degree, k)
    return math.sqrt(pull) - raan_rate * ci, raan_rate


def mean_radial_pull_s2(
    radius_m: float, inclination_rad: float, mu_m3_s2: float, degree: int, k: Constants
) -> float:
    """-<g_r> / R in 1/s^2: the point mass and zonal terms' inward pull averaged over the
    circle of radius R at that inclination (exact for degree <= 6 with 72 points)."""
    u = np.linspace(0.0, 2.0 * np.pi, 72, endpoint=False)
    ci, si = math.cos(inclination_rad), math.sin(inclination_rad)
    r = radius_m * np.column_stack([np.cos(u), np.sin(u) * ci, np.sin(u) * si])
    pull = zonal_accel(r, mu_m3_s2, degree, k)
    g_r = -mu_m3_s2 / radius_m**2 + np.mean(np.einsum("ij,ij->i", pull, r)) / radius_m
    return -g_r / radius_m
