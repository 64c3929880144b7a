"""Who is in the ring: the Walker geometry of the scenario and the seeded deorbit draw."""

from __future__ import annotations

import math

import numpy as np

from ringmpc.plant.shell import Shell


def walker(scenario) -> Shell:
    """The shell's geometry (one plane: the ring)."""
    w = scenario.shell
    return Shell(scenario.ring.satellites, w.planes, w.phasing, math.radians(w.raan_spread_deg))


def deorbited_ids(scenario) -> list[int]:
    """Explicit ids, or a deterministic draw of ``ring.deorbit`` ids from ``ring.seed``."""
    r = scenario.ring
    if r.deorbit_ids:
        return sorted(r.deorbit_ids)
    if scenario.shell.failures == "per-plane":
        per = walker(scenario).per_plane
        out = []
        for j in range(scenario.shell.planes):  # each plane its own stream: [seed, plane]
            rng = np.random.default_rng([r.seed, j])
            out += [j * per + int(i) for i in rng.choice(per, size=r.deorbit, replace=False)]
        return sorted(out)
    rng = np.random.default_rng(r.seed)
    return sorted(int(i) for i in rng.choice(r.satellites, size=r.deorbit, replace=False))


def survivor_ids(scenario) -> list[int]:
    gone = set(deorbited_ids(scenario))
    return [i for i in range(scenario.ring.satellites) if i not in gone]


def plane_members(scenario, ids=None) -> list[list[int]]:
    """``ids`` (default: the survivors) grouped by plane."""
    return walker(scenario).members(survivor_ids(scenario) if ids is None else ids)
