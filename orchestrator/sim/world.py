"""A scenario's world as the plant gets it: JSON-ready plain data (plant/spec.py WorldSpec),
for the in-process run and the swarm's plant alike."""

from __future__ import annotations

import dataclasses

from agents.kinds import CENTMPC
from messages.names import Role
from orchestrator.sim.scenario import Scenario


def world_spec(scenario: Scenario, observers=()) -> dict:
    """The plant's world, as the swarm's plant gets it (JSON-ready)."""
    ref = scenario.reference_orbit()
    orbit = {f.name: getattr(ref, f.name) for f in dataclasses.fields(ref)}
    return {
        "orbit": orbit,
        "dt_s": scenario.controller.dt_s,
        "satellites": scenario.ring.satellites,
        "survivors": scenario.survivor_ids(),
        "steps": scenario.run.steps,
        "per_side": scenario.controller.neighbors // 2,
        "integrator": dataclasses.asdict(scenario.integrator()),
        "controller": Role.CENTRAL if scenario.controller.kind == CENTMPC else Role.AGENT,
        "observers": list(observers),
        "events": scenario.events().to_json(),
        "forces": forces_spec(scenario),
        "shell": shell_spec(scenario),
    }


def shell_spec(scenario: Scenario) -> dict:
    """The Walker shell's geometry (plant.shell.Shell fields); {} for the one ring."""
    shell = scenario.walker()
    if shell.planes == 1 and shell.phasing == 0:
        return {}
    return dataclasses.asdict(shell)


def forces_spec(scenario: Scenario) -> dict:
    """The plant's force model and the survivors' properties; {} for two-body alone."""
    model = scenario.force_model()
    if not model.perturbed:
        return {}
    return {"model": dataclasses.asdict(model), "craft": dataclasses.asdict(scenario.spacecraft())}
