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
    def j_array(self) -> np.ndarray:
        return np.asarray(self.j)

    @cached_property
    def hp_sections(self) -> np.ndarray:
        """One row per height section i: h[i] km, ln c_min[i], ln c_max[i], and the inverse
        scale heights (1/km) of both columns, brahe's ln(c[i+1] / c[i]) / (h[i] - h[i+1])."""
        h = self.hp_height_km
        cols = [h[:-1]]
        cols += [np.log(c[:-1]) for c in (self.hp_min_g_km3, self.hp_max_g_km3)]
        cols += [
            np.log(c[1:] / c[:-1]) / (h[:-1] - h[1:])
            for c in (self.hp_min_g_km3, self.hp_max_g_km3)
        ]
        return np.column_stack(cols)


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


def _zonal_tables(degree: int) -> tuple[np.ndarray, np.ndarray]:
    """Polynomials in s = z / r, as coefficients of s^0..s^degree (rows), one column per
    n = 2..degree: (n + 1) P_n(s) + s P_n'(s) (the radial factor) and P_n'(s) (the polar
    one); Legendre's P_n by Bonnet's recursion on the coefficient vectors, done once."""
    p = [np.eye(degree + 1)[0], np.eye(degree + 1)[1]]  # P_0 = 1, P_1 = s
    for n in range(1, degree):
        p.append(((2 * n + 1) * np.roll(p[n], 1) - n * p[n - 1]) / (n + 1))
    power = np.arange(degree + 1)
    dp = [np.append(q[1:] * power[1:], 0.0) for q in p]  # d/ds
    radial = [(n + 1) * p[n] + np.roll(dp[n], 1) for n in range(2, degree + 1)]
    return np.column_stack(radial), np.column_stack(dp[2:])


_ZONAL = {d: np.hstack(_zonal_tables(d)) for d in range(2, MAX_ZONAL_DEGREE + 1)}
_POWERS = np.arange(MAX_ZONAL_DEGREE + 1)


def zonal_accel(r: np.ndarray, mu_m3_s2: float, degree: int, k: Constants) -> np.ndarray:
    """The zonal terms J2..J<degree> (not the point mass): the gradient of
    -mu J_n R^n P_n(z / r) / r^(n + 1), every degree at once,

        a = mu / r^2 sum_n J_n (R / r)^n [((n + 1) P_n + s P_n') r_hat - P_n' z_hat]."""
    r2 = np.einsum("ij,ij->i", r, r)
    r_norm = np.sqrt(r2)
    s = r[:, 2] / r_norm
    terms = degree - 1
    by_degree = (k.r_earth_m / r_norm)[:, None] ** _POWERS[2 : degree + 1] * k.j_array[:terms]
    both = (s[:, None] ** _POWERS[: degree + 1]) @ _ZONAL[degree]  # (M, 2 terms)
    both = np.einsum("imn,in->mi", both.reshape(-1, 2, terms), by_degree) * (mu_m3_s2 / r2)
    out = r * (both[0] / r_norm)[:, None]
    out[:, 2] -= both[1]
    return out


def geodetic_height_m(r: np.ndarray, k: Constants) -> np.ndarray:
    """Height above the WGS-84 ellipsoid by Bowring's formula (1976), one pass: 3e-9 m from
    brahe's at 150..950 km (tests/test_forces.py)."""
    a, f = k.wgs84_a_m, k.wgs84_f
    b, e2 = a * (1.0 - f), f * (2.0 - f)
    p, z = np.hypot(r[:, 0], r[:, 1]), r[:, 2]
    # the parametric latitude's first guess, tan(beta) = a z / (b p), and then the latitude,
    # both as (sin, cos) pairs from their tangents' parts: no trigonometric call
    hyp_b = np.hypot(a * z, b * p)
    sin_b, cos_b = a * z / hyp_b, b * p / hyp_b
    num = z + (a * a - b * b) / b * (sin_b * sin_b * sin_b)
    den = p - e2 * a * (cos_b * cos_b * cos_b)
    hyp = np.hypot(num, den)
    sin_phi, cos_phi = num / hyp, den / hyp
    n = a / np.sqrt(1.0 - e2 * sin_phi * sin_phi)
    return p * cos_phi + z * sin_phi - a * a / n  # well conditioned at every latitude


def harris_priester_density(r: np.ndarray, r_sun: np.ndarray, k: Constants, r_norm=None):
    """Harris-Priester density in kg/m^3 (0 outside 100..1000 km), brahe's table and lag."""
    h_km = geodetic_height_m(r, k) / 1e3
    hh = k.hp_height_km
    i = np.searchsorted(hh, h_km, side="right") - 1
    # (M, 5) rows: height, ln c_min, ln c_max, their inverse scale heights (np.clip and
    # np.where cost 8 us each on 35 values, minimum / maximum and a mask 1 us)
    section = k.hp_sections.take(np.minimum(np.maximum(i, 0), hh.size - 2), axis=0)
    ra, dec = math.atan2(r_sun[1], r_sun[0]), math.atan2(r_sun[2], math.hypot(*r_sun[:2]))
    lag = 0.523599  # the bulge's apex trails the Sun by 30 deg in right ascension (brahe's)
    cd = math.cos(dec)
    apex = np.array([cd * math.cos(ra + lag), cd * math.sin(ra + lag), math.sin(dec)])
    r_norm = np.sqrt(np.einsum("ij,ij->i", r, r)) if r_norm is None else r_norm
    c_psi2 = 0.5 + 0.5 * (r @ apex) / r_norm
    below = section[:, 0] - h_km  # km, <= 0: the exponential interpolation within the section
    d_min, d_max = np.exp(section[:, 1:3] + below[:, None] * section[:, 3:5]).T
    density = (d_min + (d_max - d_min) * (c_psi2 * c_psi2 * c_psi2)) * 1e-12  # g/km^3 -> kg/m^3
    return density * ((h_km > 100.0) & (h_km < 1000.0))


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


def illumination(r, r_sun, shadow: str, k: Constants, r_norm=None, from_sun=None, d_sun=None):
    """Fraction of the Sun's disc seen (1 lit, 0 umbra), Earth the occulter; ``from_sun`` =
    r - r_sun and its norm ``d_sun`` may be passed in (Perturbations shares them)."""
    if shadow == "off":
        return np.ones(len(r))
    if shadow == "cylindrical":
        e_sun = r_sun / np.linalg.norm(r_sun)
        along = r @ e_sun
        across = np.linalg.norm(r - along[:, None] * e_sun, axis=1)
        return np.where((along >= 1.0) | (across > k.r_earth_m), 1.0, 0.0)
    from_sun = r - r_sun if from_sun is None else from_sun
    d_sun = np.sqrt(np.einsum("ij,ij->i", from_sun, from_sun)) if d_sun is None else d_sun
    r_norm = np.sqrt(np.einsum("ij,ij->i", r, r)) if r_norm is None else r_norm
    a = np.arcsin(k.r_sun_m / d_sun)  # the Sun's apparent radius
    b = np.arcsin(k.r_earth_m / r_norm)  # the Earth's
    cos_c = np.einsum("ij,ij->i", r, from_sun) / (r_norm * d_sun)
    c = np.arccos(np.minimum(np.maximum(cos_c, -1.0), 1.0))
    lit = (c >= a + b).astype(float)
    partial = np.flatnonzero((np.abs(a - b) < c) & (c < a + b))
    if partial.size:  # the overlap of the two discs, for the few in the penumbra
        a, b, c = a[partial], b[partial], c[partial]
        x = (c * c + a * a - b * b) / (2.0 * c)
        y = np.sqrt(a * a - x * x)
        area = a * a * np.arccos(x / a) + b * b * np.arccos((c - x) / b) - c * y
        lit[partial] = 1.0 - area / (np.pi * a * a)
    return lit


def srp_accel(r, r_sun, lit, cr_area_m2_kg, k: Constants, d=None, d3=None) -> np.ndarray:
    """Cannonball solar pressure, scaled to the Sun's distance, times the lit fraction; d =
    r - r_sun and |d|^3 may be passed in."""
    d = r - r_sun if d is None else d
    d3 = np.einsum("ij,ij->i", d, d) ** 1.5 if d3 is None else d3
    return d * (lit * cr_area_m2_kg * k.p_sun_n_m2 * k.au_m**2 / d3)[:, None]


def third_body_accel(r, r_body, gm: float, d=None, d3=None) -> np.ndarray:
    """The body's pull on the satellite minus its pull on the Earth (the indirect term); d =
    r - r_body and |d|^3 may be passed in."""
    d = r - r_body if d is None else d
    d3 = np.einsum("ij,ij->i", d, d) ** 1.5 if d3 is None else d3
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
        hp = self.drag and m.density == "harris-priester"
        if not (self.srp or self.sun or self.moon or hp):
            if self.drag:
                out += drag_accel(r, v, exponential_density(r, m, k), self.ballistic_m2_kg, k)
            return out
        epc = self.epoch + t_s
        r_sun = np.asarray(self._sun(epc))
        r_norm = np.sqrt(np.einsum("ij,ij->i", r, r))
        if self.drag:
            rho = (
                harris_priester_density(r, r_sun, k, r_norm) if hp else exponential_density(r, m, k)
            )
            out += drag_accel(r, v, rho, self.ballistic_m2_kg, k)
        if self.srp or self.sun:  # one geometry for both: d = r - r_sun
            d = r - r_sun
            d2 = np.einsum("ij,ij->i", d, d)
            d_norm = np.sqrt(d2)
            d3 = d2 * d_norm
        if self.srp:
            lit = illumination(r, r_sun, m.shadow, k, r_norm, d, d_norm)
            out += srp_accel(r, r_sun, lit, self.cr_area_m2_kg, k, d, d3)
        if self.sun:
            out += third_body_accel(r, r_sun, k.gm_sun, d, d3)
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
