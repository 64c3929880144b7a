"""A Walker shell i: T/P/F: T satellites in P equally spaced planes of S = T / P each.

Plane j's node is ``raan + raan_spread j / P`` (a delta pattern spreads the nodes over 360 deg,
a star over 180); satellite ``j S + k`` (k = 0..S-1) starts at argument of latitude
``2 pi k / S + 2 pi F j / T`` in its plane. Each plane is a ring of its own: its chief is the
plane's circular orbit (the shell's ReferenceOrbit turned to the plane's node), a satellite's
cylindrical state is taken in its plane's frame and it senses satellites of its plane only.
One plane (P = 1, F = 0) is the single ring: ids, angles and frames are those of the ring.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ringmpc.plant.orbit import ReferenceOrbit


@dataclass(frozen=True)
class Shell:
    satellites: int  # T, over every plane
    planes: int = 1  # P, dividing T
    phasing: int = 0  # F in 0..P-1
    raan_spread_rad: float = 2.0 * np.pi  # the nodes span this (delta: 2 pi; star: pi)

    @property
    def per_plane(self) -> int:
        return self.satellites // self.planes

    def plane_of(self, ids) -> np.ndarray:
        """Each satellite's plane index."""
        return np.asarray(ids, dtype=int) // self.per_plane

    def slot_angles_rad(self, ids) -> np.ndarray:
        """Each satellite's argument of latitude at t = 0, in its plane."""
        ids = np.asarray(ids, dtype=int)
        slot = 2.0 * np.pi * (ids % self.per_plane) / self.per_plane
        if self.planes == 1 and self.phasing == 0:
            return slot  # the ring's 2 pi i / N, bit for bit
        return slot + 2.0 * np.pi * self.phasing * (ids // self.per_plane) / self.satellites

    def plane_orbit(self, ref: ReferenceOrbit, plane: int) -> ReferenceOrbit:
        """Plane ``plane``'s chief: ``ref`` (plane 0's) with its node turned."""
        if plane == 0:
            return ref
        turn = self.raan_spread_rad * plane / self.planes
        return dataclasses.replace(ref, raan_rad=ref.raan_rad + turn)

    def plane_orbits(self, ref: ReferenceOrbit) -> tuple[ReferenceOrbit, ...]:
        return tuple(self.plane_orbit(ref, j) for j in range(self.planes))

    def members(self, ids) -> list[list[int]]:
        """``ids`` grouped by plane (plane order, id order within)."""
        out: list[list[int]] = [[] for _ in range(self.planes)]
        for sat, plane in zip(ids, self.plane_of(list(ids)).tolist(), strict=True):
            out[plane].append(int(sat))
        return out


@dataclass(frozen=True)
class PlaneRows:
    """Which rows of the plant's state belong to which plane (plane order); a cache of
    index arrays so a step's frame changes are P vectorized calls."""

    plane_of_row: tuple[int, ...]

    @cached_property
    def rows(self) -> tuple[np.ndarray, ...]:
        return rows_by_plane(self.plane_of_row)


def rows_by_plane(planes) -> tuple[np.ndarray, ...]:
    """Each plane's row indices, planes 0 .. the highest present (an absent one: empty)."""
    planes = np.asarray(planes, dtype=int)
    count = int(planes.max()) + 1 if planes.size else 0
    return tuple(np.flatnonzero(planes == j) for j in range(count))
