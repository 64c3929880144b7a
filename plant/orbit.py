"""Constants and the reference ("virtual chief") circular orbit."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

MU_EARTH_M3_S2 = 3.986004418e14  # EGM96 / WGS-84 GM
R_EARTH_M = 6378137.0  # WGS-84 equatorial radius


@dataclass(frozen=True)
class ReferenceOrbit:
    """Circular orbit of radius R; the chief's argument of latitude is n t (0 at t = 0).

    n is the natural rate of a satellite on the circle of radius R: the Keplerian rate, or
    under zonal gravity the rate the field's mean pull allows (``zonal_rate_rad_s``, set by
    the scenario, docs/FIDELITY.md), the plane then turning about the pole at
    ``raan_rate_rad_s``. ``chief_period_s`` sets the chief's period apart from that (a reading
    of the paper, docs/CALIBRATION.md): the frame turns at 2 pi / chief_period_s while a
    satellite on the circle still moves at the natural rate.
    """

    altitude_m: float = 500e3
    mu_m3_s2: float = MU_EARTH_M3_S2
    earth_radius_m: float = R_EARTH_M
    inclination_rad: float = 0.0
    raan_rad: float = 0.0
    chief_period_s: float = 0.0  # 0: the natural rate's
    zonal_rate_rad_s: float = 0.0  # 0: no zonal field; else the circle's rate in its mean pull
    raan_rate_rad_s: float = 0.0  # the node's drift (J2), 0 for a fixed plane
    mean_sma_m: float = 0.0  # > 0: the ring starts on this J2 mean orbit (plant/chief.py)

    @property
    def radius_m(self) -> float:
        return self.earth_radius_m + self.altitude_m

    @property
    def keplerian_rate_rad_s(self) -> float:
        """sqrt(mu / R^3): the rate of a circular orbit of radius R."""
        return float(np.sqrt(self.mu_m3_s2 / self.radius_m**3))

    @property
    def natural_rate_rad_s(self) -> float:
        """The rate of a free satellite on the circle of radius R."""
        return self.zonal_rate_rad_s or self.keplerian_rate_rad_s

    @property
    def mean_motion_rad_s(self) -> float:
        """The chief's (and the frame's) rate n."""
        if self.chief_period_s > 0.0:
            return 2.0 * np.pi / self.chief_period_s
        return self.natural_rate_rad_s

    @property
    def period_s(self) -> float:
        return 2.0 * np.pi / self.mean_motion_rad_s

    @cached_property
    def plane_to_eci(self) -> np.ndarray:
        """Columns at t = 0: ascending-node direction, in-plane normal to it, orbit normal."""
        return plane_matrix(self.inclination_rad, np.asarray(self.raan_rad))

    def plane_at(self, t_s) -> np.ndarray:
        """plane_to_eci at time t_s: (3, 3), or (M, 3, 3) for an array of times."""
        if self.raan_rate_rad_s == 0.0:
            return self.plane_to_eci
        return plane_matrix(self.inclination_rad, self.raan_rad + self.raan_rate_rad_s * t_s)


def plane_matrix(inclination_rad: float, raan_rad) -> np.ndarray:
    """(3, 3), or (M, 3, 3) for an array of nodes: plane_to_eci's columns."""
    ci, si = np.cos(inclination_rad), np.sin(inclination_rad)
    co, so = np.cos(raan_rad), np.sin(raan_rad)
    zero, one = np.zeros_like(co), np.ones_like(co)
    rows = [[co, -so * ci, so * si], [so, co * ci, -co * si], [zero, si * one, ci * one]]
    return np.moveaxis(np.array(rows, dtype=float), (0, 1), (-2, -1))
