"""The same perturbations as plant/forces.py, each from brahe's own function, one satellite
per call: the reference the compiled forces are held to, and ``[plant] backend = "brahe"``
for a user who wants the library's numbers at the library's cost (about 15 us per satellite
and evaluation with every force on, benchmarks/bench_plant_forces.py)."""

from __future__ import annotations

import brahe
import numpy as np

from ringmpc.plant.forces import ForceModel, Spacecraft, brahe_constants

_SHADOW = {"cylindrical": brahe.eclipse_cylindrical, "conical": brahe.eclipse_conical}


class LibraryPerturbations:
    """accel(t_s, r, v) -> (M, 3) ECI m/s^2, brahe per satellite."""

    def __init__(self, model: ForceModel, craft: Spacecraft, mu_m3_s2: float):
        self.model, self.craft, self.mu = model, craft, mu_m3_s2
        self.k = brahe_constants()
        self.epoch = brahe.Epoch(model.epoch_utc)
        self.eye = np.eye(3)

    def zonal(self, r_i: np.ndarray) -> np.ndarray:
        """brahe's zonal field minus its point mass, rescaled to our mu (brahe's is fixed)."""
        k, d = self.k, self.model.degree
        full = brahe.accel_earth_zonal_gravity(r_i, d)
        point = brahe.accel_point_mass_gravity(r_i, np.zeros(3), k.gm_earth)
        return (full - point) * (self.mu / k.gm_earth)

    def density(self, r_i: np.ndarray, r_sun: np.ndarray | None) -> float:
        m = self.model
        if m.density == "harris-priester":
            return brahe.density_harris_priester(r_i, r_sun)
        h = np.linalg.norm(r_i) - self.k.r_earth_m  # brahe's propagator's exponential model
        return m.exp_density_kg_m3 * np.exp(-(h - m.exp_base_altitude_m) / m.exp_scale_height_m)

    def accel(self, t_s: float, r: np.ndarray, v: np.ndarray) -> np.ndarray:
        m, c, f = self.model, self.craft, self.model.forces
        epc = self.epoch + t_s
        r_sun = np.asarray(brahe.sun_position(epc))
        out = np.zeros_like(r)
        for i in range(len(r)):
            r_i, x_i = r[i], np.concatenate([r[i], v[i]])
            if m.degree:
                out[i] += self.zonal(r_i)
            if "drag" in f:
                rho = self.density(r_i, r_sun)
                mass, area, cd = c.mass_kg[i], c.drag_area_m2[i], c.drag_coefficient[i]
                out[i] += brahe.accel_drag(x_i, rho, mass, area, cd, self.eye)
            if "srp" in f:
                lit = 1.0 if m.shadow == "off" else _SHADOW[m.shadow](r_i, r_sun)
                out[i] += lit * brahe.accel_solar_radiation_pressure(
                    r_i, r_sun, c.mass_kg[i], c.reflectivity[i], c.srp_area_m2[i], self.k.p_sun_n_m2
                )
            if "sun" in f:
                out[i] += brahe.accel_third_body_sun(epc, r_i)
            if "moon" in f:
                out[i] += brahe.accel_third_body_moon(epc, r_i)
        return out
