"""The [plant] section's force model, and whether the ring flies the zonal chief."""

from __future__ import annotations

import dataclasses

from ringmpc.messages.options import pick
from ringmpc.orchestrator.scenario.schema import PlantConfig
from ringmpc.plant.forces import ForceModel


def force_model(plant: PlantConfig) -> ForceModel:
    return dataclasses.replace(pick(ForceModel, plant), forces=tuple(plant.forces))


def uses_zonal_chief(plant: PlantConfig) -> bool:
    degree = force_model(plant).degree
    return plant.chief == "zonal" or (plant.chief == "auto" and degree > 0)
