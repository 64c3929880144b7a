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

    n is the Keplerian rate of R unless ``chief_period_s`` sets the chief's period (a reading
    of the paper, docs/CALIBRATION.md): then the frame turns at 2 pi / chief_period_s while a
    satellite on the circle of radius R still moves at the Keplerian rate.
    """

    altitude_m: float = 500e3
    mu_m3_s2: float = MU_EARTH_M3_S2
    earth_radius_m: float = R_EARTH_M
    inclination_rad: float = 0.0
    raan_rad: float = 0.0
    chief_period_s: float = 0.0  # 0: Keplerian

    @property
    def radius_m(self) -> float:
        return self.earth_radius_m + self.altitude_m

    @property
    def keplerian_rate_rad_s(self) -> float:
        """sqrt(mu / R^3): the rate of a circular orbit of radius R."""
        return float(np.sqrt(self.mu_m3_s2 / self.radius_m**3))

    @property
    def mean_motion_rad_s(self) -> float:
        """The chief's (and the frame's) rate n."""
        if self.chief_period_s > 0.0:
            return 2.0 * np.pi / self.chief_period_s
        return self.keplerian_rate_rad_s

    @property
    def period_s(self) -> float:
        return 2.0 * np.pi / self.mean_motion_rad_s

    @cached_property
    def plane_to_eci(self) -> np.ndarray:
        """Columns: ascending-node direction, in-plane normal to it, orbit normal (3, 3)."""
        ci, si = np.cos(self.inclination_rad), np.sin(self.inclination_rad)
        co, so = np.cos(self.raan_rad), np.sin(self.raan_rad)
        return np.array([[co, -so * ci, so * si], [so, co * ci, -co * si], [0.0, si, ci]])
