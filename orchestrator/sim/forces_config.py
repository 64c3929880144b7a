"""The scenario's ``[plant]`` force settings: their checks, the force model and the
per-satellite properties the plant gets (plant/forces.py, docs/FIDELITY.md)."""

from __future__ import annotations

import math
from datetime import datetime

import numpy as np

from plant.forces import (
    BACKENDS,
    DENSITY_MODELS,
    FORCES,
    MAX_ZONAL_DEGREE,
    SHADOW_MODELS,
    ForceModel,
    Spacecraft,
)  # fmt: skip

CHIEFS = ("auto", "keplerian", "zonal")
CRAFT_FIELDS = ("mass_kg", "drag_area_m2", "drag_coefficient", "srp_area_m2", "reflectivity")
SPREAD_TAG = 0xD7A6  # the spread's random stream, apart from the deorbit draw's
EPOCH_FORMATS = ("%Y-%m-%dT%H:%M:%SZ", "%Y-%m-%dT%H:%M:%S.%fZ")


class ForceSettingError(ValueError):
    """One-line message naming the ``plant.<field>`` at fault."""


def _require(ok: bool, message: str) -> None:
    if not ok:
        raise ForceSettingError(message)


def parse_epoch(text: str) -> datetime | None:
    for fmt in EPOCH_FORMATS:
        try:
            return datetime.strptime(text, fmt)
        except ValueError:
            pass
    return None


def force_model(plant) -> ForceModel:
    """The plant's force model from a checked PlantConfig."""
    return ForceModel(
        forces=tuple(plant.forces), zonal_degree=plant.zonal_degree, density=plant.density,
        exp_density_kg_m3=plant.exp_density_kg_m3,
        exp_base_altitude_m=plant.exp_base_altitude_m,
        exp_scale_height_m=plant.exp_scale_height_m, shadow=plant.shadow,
        epoch_utc=plant.epoch_utc, backend=plant.backend,
    )  # fmt: skip


def uses_zonal_chief(plant) -> bool:
    degree = force_model(plant).degree
    return plant.chief == "zonal" or (plant.chief == "auto" and degree > 0)


def spacecraft(plant, mass_kg: float, satellites: int, seed: int, ids) -> Spacecraft:
    """Each satellite's properties, for the plant rows ``ids``: the common values, the seeded
    spread of the drag area (one draw per satellite of the whole ring, so a satellite's
    value does not depend on who else survives), then the explicit per-satellite rows."""
    table = np.tile(
        [mass_kg, plant.drag_area_m2, plant.drag_coefficient, plant.srp_area_m2,
         plant.reflectivity],
        (satellites, 1),
    )  # fmt: skip
    if plant.ballistic_spread > 0.0:
        draw = np.random.default_rng([seed, SPREAD_TAG]).standard_normal(satellites)
        table[:, 1] *= np.maximum(0.1, 1.0 + plant.ballistic_spread * draw)
    for row in plant.spacecraft:
        table[int(row[0]), :] = row[1:]
    rows = table[list(ids)]
    return Spacecraft(*(tuple(float(x) for x in rows[:, j]) for j in range(len(CRAFT_FIELDS))))


def validate_forces(plant, satellites: int) -> None:
    """Raise ForceSettingError naming the first bad ``plant`` force field."""
    bad = [f for f in plant.forces if f not in FORCES]
    _require(not bad, f"plant.forces: each must be one of {', '.join(FORCES)}, got {bad}")
    _require(
        len(set(plant.forces)) == len(plant.forces),
        f"plant.forces: each force once, got {plant.forces}",
    )
    _require(
        not {"j2", "zonal"} <= set(plant.forces),
        "plant.forces: give either j2 or zonal (J2..J<zonal_degree>), not both",
    )
    _require(
        2 <= plant.zonal_degree <= MAX_ZONAL_DEGREE,
        f"plant.zonal_degree: must lie in 2..{MAX_ZONAL_DEGREE}, got {plant.zonal_degree}",
    )
    for name, allowed in (("density", DENSITY_MODELS), ("shadow", SHADOW_MODELS),
                          ("chief", CHIEFS), ("backend", BACKENDS)):  # fmt: skip
        value = getattr(plant, name)
        _require(
            value in allowed,
            f"plant.{name}: must be one of {', '.join(allowed)}, got {value!r}",
        )
    epoch = parse_epoch(plant.epoch_utc)
    _require(
        epoch is not None and 1950 <= epoch.year <= 2100,
        f"plant.epoch_utc: must be a UTC time YYYY-MM-DDTHH:MM:SSZ in 1950..2100 (the "
        f"analytic Sun and Moon), got {plant.epoch_utc!r}",
    )
    _validate_craft(plant, satellites)


def _positive(name: str, value: float) -> None:
    _require(math.isfinite(value) and value > 0.0, f"plant.{name}: must be > 0, got {value!r}")


def _validate_craft(plant, satellites: int) -> None:
    for name in ("exp_density_kg_m3", "exp_scale_height_m", "drag_area_m2",
                 "drag_coefficient", "srp_area_m2", "reflectivity"):  # fmt: skip
        _positive(name, getattr(plant, name))
    spread = plant.ballistic_spread
    _require(
        math.isfinite(spread) and 0.0 <= spread <= 1.0,
        f"plant.ballistic_spread: must lie in [0, 1], got {spread!r}",
    )
    for row in plant.spacecraft:
        ok = len(row) == 1 + len(CRAFT_FIELDS) and float(row[0]).is_integer()
        ok = ok and 0 <= row[0] < satellites and all(math.isfinite(x) and x > 0 for x in row[1:])
        _require(
            ok,
            f"plant.spacecraft: each must be [sat, {', '.join(CRAFT_FIELDS)}] with sat in "
            f"0..{satellites - 1} and positive values, got {row}",
        )
