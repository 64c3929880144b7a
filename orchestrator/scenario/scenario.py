"""A scenario: the sections of the schema joined, frozen, checked on every change."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from orchestrator.scenario.checks import checked
from orchestrator.scenario.errors import ScenarioError
from orchestrator.scenario.ring import deorbited_ids, survivor_ids
from orchestrator.scenario.schema import (
    ControllerConfig,
    ConventionsConfig,
    FaultsConfig,
    OrbitConfig,
    PlantConfig,
    RingConfig,
    RunConfig,
    ShellConfig,
)


@dataclass(frozen=True)
class Scenario:
    orbit: OrbitConfig = field(default_factory=OrbitConfig)
    ring: RingConfig = field(default_factory=RingConfig)
    shell: ShellConfig = field(default_factory=ShellConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    run: RunConfig = field(default_factory=RunConfig)
    plant: PlantConfig = field(default_factory=PlantConfig)
    faults: FaultsConfig = field(default_factory=FaultsConfig)
    conventions: ConventionsConfig = field(default_factory=ConventionsConfig)

    def replace(self, section: str, **values) -> Scenario:
        """A copy with some fields of one section changed, then checked again."""
        new = dataclasses.replace(
            self, **{section: dataclasses.replace(getattr(self, section), **values)}
        )
        return checked(new)

    def with_fields(self, values: dict) -> Scenario:
        """A copy with fields named by their dotted names ("controller.kind") changed, then
        checked once: how the flags, the sweeps and the studies set a scenario."""
        by_section: dict[str, dict] = {}
        for dotted, value in values.items():
            section, _, name = dotted.partition(".")
            known = getattr(self, section, None)
            if not dataclasses.is_dataclass(known) or name not in known.__dataclass_fields__:
                raise ScenarioError(f"{dotted}: no such scenario field")
            by_section.setdefault(section, {})[name] = value
        parts = {k: dataclasses.replace(getattr(self, k), **v) for k, v in by_section.items()}
        return checked(dataclasses.replace(self, **parts))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def deorbited_ids(self) -> list[int]:
        return deorbited_ids(self)

    def survivor_ids(self) -> list[int]:
        return survivor_ids(self)
