"""The perturbing accelerations of plant/forces.py, compiled with Numba: one loop over the
satellites that evaluates every force of the model per satellite in scalars.

Why compiled: at the paper's 35 satellites a numpy evaluation is call overhead, about 1 us
per array operation whatever the size, and the forces take some 350 of them (345 us an
evaluation, 4.8x the two-body plant's time per step); this loop takes a few microseconds
(benchmarks/bench_plant_forces.py). The formulas are the ones brahe's functions use, held to
them in tests/test_forces.py. Imported only by perturbed plants (Numba costs ~0.5 s to
import); the compiled code is cached beside this file.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

_JIT: dict[str, Any] = {"cache": True, "error_model": "numpy", "nogil": True}

# Offsets into the packed constants (pack_constants): one float array, so a call types one
# argument where fourteen scalars would cost the dispatcher ~0.3 us each.
MU, R_EARTH, OMEGA, WGS_A, WGS_F, AU, P_SUN, R_SUN, GM_SUN, GM_MOON = range(10)
EXP_RHO0, EXP_H0, EXP_H = 10, 11, 12
SIZE = 13
# shadow and density codes
SHADOW_CODE = {"off": 0, "cylindrical": 1, "conical": 2}
DENSITY_CODE = {"exponential": 1, "harris-priester": 2}  # 0: no drag
HP_LAG_RAD = 0.523599  # the diurnal bulge trails the Sun by 30 deg in right ascension (brahe's)


def pack_constants(k, mu_m3_s2: float, model=None) -> np.ndarray:
    """k: plant.forces.Constants; model: plant.forces.ForceModel (the exponential atmosphere)."""
    c = np.zeros(SIZE)
    c[MU], c[R_EARTH], c[OMEGA] = mu_m3_s2, k.r_earth_m, k.omega_earth_rad_s
    c[WGS_A], c[WGS_F], c[AU], c[P_SUN] = k.wgs84_a_m, k.wgs84_f, k.au_m, k.p_sun_n_m2
    c[R_SUN], c[GM_SUN], c[GM_MOON] = k.r_sun_m, k.gm_sun, k.gm_moon
    if model is not None:
        c[EXP_RHO0] = model.exp_density_kg_m3
        c[EXP_H0], c[EXP_H] = model.exp_base_altitude_m, model.exp_scale_height_m
    return c


# One satellite at a time ---------------------------------------------------------------


@njit(**_JIT)
def bulge_apex_of(sx, sy, sz):
    """Unit vector to the Harris-Priester bulge's apex: the Sun's direction, 30 deg later in
    right ascension."""
    ra = math.atan2(sy, sx)
    dec = math.atan2(sz, math.hypot(sx, sy))
    cd = math.cos(dec)
    return np.array([cd * math.cos(ra + HP_LAG_RAD), cd * math.sin(ra + HP_LAG_RAD), math.sin(dec)])


@njit(**_JIT)
def zonal_one(x, y, z, mu, degree, r_earth, j):
    """The zonal terms J2..J<degree> (not the point mass): the gradient of
    -mu J_n R^n P_n(s) / r^(n + 1), s = z / r,

        a = mu / r^2 sum_n J_n (R / r)^n [((n + 1) P_n + s P_n') r_hat - P_n' z_hat],

    Legendre's P_n by Bonnet's recursion and P_n' by P'_(n+1) = P'_(n-1) + (2n + 1) P_n."""
    r2 = x * x + y * y + z * z
    r = math.sqrt(r2)
    s = z / r
    q = r_earth / r
    p_prev, p = 1.0, s  # P_0, P_1
    dp_prev, dp = 0.0, 1.0  # P_0', P_1'
    qn = q
    radial = polar = 0.0
    for n in range(1, degree):
        p_next = ((2 * n + 1) * s * p - n * p_prev) / (n + 1)
        dp_next = dp_prev + (2 * n + 1) * p
        p_prev, p, dp_prev, dp = p, p_next, dp, dp_next
        qn *= q  # (R / r)^(n + 1)
        weight = j[n - 1] * qn
        radial += weight * ((n + 2) * p + s * dp)
        polar += weight * dp
    scale = mu / r2
    radial *= scale / r
    return radial * x, radial * y, radial * z - polar * scale


@njit(**_JIT)
def geodetic_height_one(x, y, z, a, f):
    """Height above the ellipsoid (a, f) by Bowring's formula (1976), one pass: the parametric
    latitude's first guess tan(beta) = a z / (b p), then the latitude, both as (sin, cos)
    pairs from their tangents' parts (no trigonometric call)."""
    b, e2 = a * (1.0 - f), f * (2.0 - f)
    p = math.hypot(x, y)
    hyp_b = math.hypot(a * z, b * p)
    sin_b, cos_b = a * z / hyp_b, b * p / hyp_b
    num = z + (a * a - b * b) / b * (sin_b * sin_b * sin_b)
    den = p - e2 * a * (cos_b * cos_b * cos_b)
    hyp = math.hypot(num, den)
    sin_phi, cos_phi = num / hyp, den / hyp
    n = a / math.sqrt(1.0 - e2 * sin_phi * sin_phi)
    return p * cos_phi + z * sin_phi - a * a / n  # well conditioned at every latitude


@njit(**_JIT)
def harris_priester_one(x, y, z, r, apex, c, hp_height_km, hp_sections):
    """Harris-Priester density in kg/m^3, 0 outside 100..1000 km; ``hp_sections`` rows:
    height km, ln c_min, ln c_max and the two inverse scale heights (1/km)."""
    h_km = geodetic_height_one(x, y, z, c[WGS_A], c[WGS_F]) / 1e3
    if not (100.0 < h_km < 1000.0):
        return 0.0
    lo, hi = 0, hp_height_km.size - 2  # the section with height[i] <= h < height[i + 1]
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if hp_height_km[mid] <= h_km:
            lo = mid
        else:
            hi = mid - 1
    row = hp_sections[lo]
    below = row[0] - h_km  # km, <= 0: the exponential interpolation within the section
    d_min = math.exp(row[1] + below * row[3])
    d_max = math.exp(row[2] + below * row[4])
    c_psi2 = 0.5 + 0.5 * (x * apex[0] + y * apex[1] + z * apex[2]) / r
    return (d_min + (d_max - d_min) * (c_psi2 * c_psi2 * c_psi2)) * 1e-12  # g/km^3 -> kg/m^3


@njit(**_JIT)
def illumination_one(x, y, z, r, r_sun, shadow, c):
    """Fraction of the Sun's disc seen (1 lit, 0 umbra), the Earth the occulter: shadow 0 off
    (always lit), 1 cylindrical, 2 conical (brahe's eclipse_conical, the discs' overlap)."""
    if shadow == 0:
        return 1.0
    sx, sy, sz = r_sun[0], r_sun[1], r_sun[2]
    if shadow == 1:
        s_norm = math.sqrt(sx * sx + sy * sy + sz * sz)
        ex, ey, ez = sx / s_norm, sy / s_norm, sz / s_norm
        along = x * ex + y * ey + z * ez
        cx, cy, cz = x - along * ex, y - along * ey, z - along * ez
        lit = along >= 1.0 or math.sqrt(cx * cx + cy * cy + cz * cz) > c[R_EARTH]
        return 1.0 if lit else 0.0
    dx, dy, dz = x - sx, y - sy, z - sz
    d_sun = math.sqrt(dx * dx + dy * dy + dz * dz)
    a = math.asin(c[R_SUN] / d_sun)  # the Sun's apparent radius
    b = math.asin(c[R_EARTH] / r)  # the Earth's
    cos_c = (x * dx + y * dy + z * dz) / (r * d_sun)
    cc = math.acos(min(max(cos_c, -1.0), 1.0))
    if cc >= a + b:
        return 1.0
    if not (abs(a - b) < cc):
        return 0.0
    px = (cc * cc + a * a - b * b) / (2.0 * cc)
    py = math.sqrt(a * a - px * px)
    area = a * a * math.acos(px / a) + b * b * math.acos((cc - px) / b) - cc * py
    return 1.0 - area / (math.pi * a * a)


# Every satellite, every force ------------------------------------------------------------


@njit(**_JIT)
def accel_all(
    r, v, out, c, degree, j, density, hp_height_km, hp_sections, ballistic_m2_kg,
    srp, shadow, cr_area_m2_kg, sun, moon, r_sun, r_moon,
):  # fmt: skip
    """out[i] = the perturbing acceleration (ECI m/s^2) of satellite i: zonal J2..J<degree>
    (degree 0: none), drag (density 0 none, 1 exponential, 2 Harris-Priester) with the air
    turning with the Earth, cannonball SRP scaled to the Sun's distance times the lit
    fraction, the Sun's and the Moon's pull minus their pull on the Earth. ``out`` is
    overwritten (it may come from np.empty)."""
    w = c[OMEGA]
    sx, sy, sz = r_sun[0], r_sun[1], r_sun[2]
    if density == 2:
        apex = bulge_apex_of(sx, sy, sz)
    s3 = (sx * sx + sy * sy + sz * sz) ** 1.5
    mx, my, mz = r_moon[0], r_moon[1], r_moon[2]
    m3 = (mx * mx + my * my + mz * mz) ** 1.5
    srp_scale = c[P_SUN] * c[AU] * c[AU]
    for i in range(r.shape[0]):
        x, y, z = r[i, 0], r[i, 1], r[i, 2]
        ax = ay = az = 0.0
        rn = math.sqrt(x * x + y * y + z * z)
        if degree >= 2:
            ax, ay, az = zonal_one(x, y, z, c[MU], degree, c[R_EARTH], j)
        if density:
            if density == 1:
                rho = c[EXP_RHO0] * math.exp(-(rn - c[R_EARTH] - c[EXP_H0]) / c[EXP_H])
            else:
                rho = harris_priester_one(x, y, z, rn, apex, c, hp_height_km, hp_sections)
            ux, uy, uz = v[i, 0] + w * y, v[i, 1] - w * x, v[i, 2]  # v - w z x r
            k = -0.5 * rho * ballistic_m2_kg[i] * math.sqrt(ux * ux + uy * uy + uz * uz)
            ax += k * ux
            ay += k * uy
            az += k * uz
        if srp or sun:
            dx, dy, dz = x - sx, y - sy, z - sz
            d2 = dx * dx + dy * dy + dz * dz
            d3 = d2 * math.sqrt(d2)
            if srp:
                lit = illumination_one(x, y, z, rn, r_sun, shadow, c)
                k = lit * cr_area_m2_kg[i] * srp_scale / d3
                ax += k * dx
                ay += k * dy
                az += k * dz
            if sun:
                g = c[GM_SUN]
                ax -= g * (dx / d3 + sx / s3)
                ay -= g * (dy / d3 + sy / s3)
                az -= g * (dz / d3 + sz / s3)
        if moon:
            dx, dy, dz = x - mx, y - my, z - mz
            d2 = dx * dx + dy * dy + dz * dz
            d3 = d2 * math.sqrt(d2)
            g = c[GM_MOON]
            ax -= g * (dx / d3 + mx / m3)
            ay -= g * (dy / d3 + my / m3)
            az -= g * (dz / d3 + mz / m3)
        out[i, 0] = ax
        out[i, 1] = ay
        out[i, 2] = az


# Array forms of single terms (the chief's mean pull, the tests) ----------------------------


@njit(**_JIT)
def zonal_rows(r, mu, degree, r_earth, j):
    out = np.empty_like(r)
    for i in range(r.shape[0]):
        ax, ay, az = zonal_one(r[i, 0], r[i, 1], r[i, 2], mu, degree, r_earth, j)
        out[i, 0], out[i, 1], out[i, 2] = ax, ay, az
    return out


@njit(**_JIT)
def geodetic_height_rows(r, a, f):
    out = np.empty(r.shape[0])
    for i in range(r.shape[0]):
        out[i] = geodetic_height_one(r[i, 0], r[i, 1], r[i, 2], a, f)
    return out


@njit(**_JIT)
def harris_priester_rows(r, apex, c, hp_height_km, hp_sections):
    out = np.empty(r.shape[0])
    for i in range(r.shape[0]):
        x, y, z = r[i, 0], r[i, 1], r[i, 2]
        rn = math.sqrt(x * x + y * y + z * z)
        out[i] = harris_priester_one(x, y, z, rn, apex, c, hp_height_km, hp_sections)
    return out


@njit(**_JIT)
def illumination_rows(r, r_sun, shadow, c):
    out = np.empty(r.shape[0])
    for i in range(r.shape[0]):
        x, y, z = r[i, 0], r[i, 1], r[i, 2]
        rn = math.sqrt(x * x + y * y + z * z)
        out[i] = illumination_one(x, y, z, rn, r_sun, shadow, c)
    return out
