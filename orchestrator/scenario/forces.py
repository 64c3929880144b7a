"""The [plant] section's force model, and whether the ring flies the zonal chief."""

from __future__ import annotations

import dataclasses

from ringmpc.agents.configs import FEEDFORWARD_FORCES
from ringmpc.messages.options import pick
from ringmpc.orchestrator.scenario.schema import PlantConfig
from ringmpc.plant.forces import ForceModel


def force_model(plant: PlantConfig) -> ForceModel:
    return dataclasses.replace(pick(ForceModel, plant), forces=tuple(plant.forces))


def uses_zonal_chief(plant: PlantConfig) -> bool:
    degree = force_model(plant).degree
    return plant.chief == "zonal" or (plant.chief == "auto" and degree > 0)


def mean_guidance_possible(s) -> bool:
    """Can the controllers be told J2 mean states: zonal terms, the zonal chief (the ring's
    mean orbit) and an inclined orbit (on the equator the zonal chief is an exact circle)?"""
    return (
        force_model(s.plant).degree > 0
        and uses_zonal_chief(s.plant)
        and (0.0 < s.orbit.inclination_deg < 180.0)
    )


def guidance(s) -> str:
    """What the controllers are told (plant.spec.GUIDANCES): controller.guidance, auto
    resolved (mean where it is possible)."""
    chosen = s.controller.guidance
    if chosen == "auto":
        return "mean" if mean_guidance_possible(s) else "osculating"
    return chosen


def feedforward_forces(s) -> tuple[str, ...]:
    """The forces the satellites model on board (agents/feedforward.py): controller.
    feedforward, auto resolved (the plant's drag and srp)."""
    chosen = list(s.controller.feedforward)
    if chosen == ["auto"]:
        chosen = list(s.plant.forces)
    return tuple(f for f in FEEDFORWARD_FORCES if f in chosen)
