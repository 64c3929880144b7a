"""The scenario: its schema, loading, checks and the build of what a run needs.

``schema`` declares every field once; ``load`` reads TOML or a dict and checks each field;
``rules`` checks what spans fields; ``build`` turns a scenario into the bundle a run takes;
``flags``, ``json_schema`` and ``reference`` generate the command line's scenario flags, the
editor schema and docs/SCENARIO.md from the schema.
"""

from ringmpc.orchestrator.scenario.build import Built, as_built, build
from ringmpc.orchestrator.scenario.errors import ScenarioError
from ringmpc.orchestrator.scenario.load import load_scenario, scenario_from_dict
from ringmpc.orchestrator.scenario.scenario import Scenario

__all__ = [
    "Built",
    "as_built",
    "Scenario",
    "ScenarioError",
    "build",
    "load_scenario",
    "scenario_from_dict",
]
