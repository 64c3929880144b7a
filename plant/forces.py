"""Perturbing accelerations on every satellite at once: zonal gravity J2..J6, drag, solar
radiation pressure with Earth's shadow, the Sun and the Moon (docs/FIDELITY.md).

The physics and every constant are brahe's (the library the plant is held to,
tests/test_forces.py): the zonal coefficients and their radius, the Harris-Priester table,
the Sun and Moon ephemerides (called once per evaluation, for all satellites). What is ours is
the loop: brahe's functions take one satellite per Python call, which costs 20-35 us per
satellite and evaluation with every force on (benchmarks/bench_plant_forces.py), so the same
formulas are compiled once, as one loop over the satellites, in plant/force_kernels.py
(Numba): under 1 us per satellite and evaluation. ``backend = "brahe"``
(plant/forces_library.py) calls the library per satellite instead.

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
BACKENDS = ("compiled", "brahe")  # compiled: plant/force_kernels.py
# the virtual chief (plant/chief.py); auto: the zonal one when zonal terms act
CHIEFS = ("auto", "keplerian", "zonal")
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
    backend: str = "compiled"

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

    from ringmpc.plant.harris_priester import HP_HEIGHT_KM, HP_MAX_G_KM3, HP_MIN_G_KM3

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


# The force formulas, for arrays of satellites (r: (M, 3) ECI): plant/force_kernels.py ------


def _kernels():
    from ringmpc.plant import force_kernels  # Numba: only perturbed plants pay its import

    return force_kernels


def zonal_accel(r: np.ndarray, mu_m3_s2: float, degree: int, k: Constants) -> np.ndarray:
    """The zonal terms J2..J<degree> (not the point mass), (M, 3) m/s^2."""
    fk = _kernels()
    r = np.ascontiguousarray(r, dtype=float)
    return fk.zonal_rows(r, float(mu_m3_s2), int(degree), k.r_earth_m, k.j_array)


def geodetic_height_m(r: np.ndarray, k: Constants) -> np.ndarray:
    """Height above the WGS-84 ellipsoid by Bowring's formula: 3e-9 m from brahe's at
    150..950 km (tests/test_forces.py)."""
    fk = _kernels()
    return fk.geodetic_height_rows(np.ascontiguousarray(r, dtype=float), k.wgs84_a_m, k.wgs84_f)


def harris_priester_density(r: np.ndarray, r_sun: np.ndarray, k: Constants) -> np.ndarray:
    """Harris-Priester density in kg/m^3 (0 outside 100..1000 km), brahe's table and lag."""
    fk = _kernels()
    r = np.ascontiguousarray(r, dtype=float)
    apex = fk.bulge_apex_of(*(float(x) for x in r_sun))
    c = fk.pack_constants(k, k.gm_earth)
    return fk.harris_priester_rows(r, apex, c, k.hp_height_km, k.hp_sections)


def illumination(r: np.ndarray, r_sun: np.ndarray, shadow: str, k: Constants) -> np.ndarray:
    """Fraction of the Sun's disc seen (1 lit, 0 umbra), the Earth the occulter."""
    fk = _kernels()
    r = np.ascontiguousarray(r, dtype=float)
    c = fk.pack_constants(k, k.gm_earth)
    return fk.illumination_rows(r, np.asarray(r_sun, dtype=float), fk.SHADOW_CODE[shadow], c)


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
        fk = self._fk = _kernels()
        self._c = fk.pack_constants(self.k, mu_m3_s2, model)
        self._density = fk.DENSITY_CODE[model.density] if "drag" in f else 0
        self._shadow = fk.SHADOW_CODE[model.shadow]
        self.srp, self.sun, self.moon = "srp" in f, "sun" in f, "moon" in f
        hp = self._density == fk.DENSITY_CODE["harris-priester"]  # its bulge follows the Sun
        self._needs_sun = self.srp or self.sun or hp
        self._no_body = np.zeros(3)

    @cached_property
    def ballistic_m2_kg(self) -> np.ndarray:
        c = self.craft
        return c.column("drag_coefficient") * c.column("drag_area_m2") / c.column("mass_kg")

    @cached_property
    def cr_area_m2_kg(self) -> np.ndarray:
        c = self.craft
        return c.column("reflectivity") * c.column("srp_area_m2") / c.column("mass_kg")

    def accel(self, t_s: float, r: np.ndarray, v: np.ndarray) -> np.ndarray:
        k, fk = self.k, self._fk
        r_sun = r_moon = self._no_body
        if self._needs_sun or self.moon:
            epc = self.epoch + t_s
            if self._needs_sun:
                r_sun = np.asarray(self._sun(epc))
            if self.moon:
                r_moon = np.asarray(self._moon(epc))
        out = np.empty(r.shape)
        fk.accel_all(
            np.ascontiguousarray(r), np.ascontiguousarray(v), out, self._c, self.model.degree,
            k.j_array, self._density, k.hp_height_km, k.hp_sections, self.ballistic_m2_kg,
            self.srp, self._shadow, self.cr_area_m2_kg, self.sun, self.moon, r_sun, r_moon,
        )  # fmt: skip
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
