"""Reading a scenario: from TOML or a dict, through the one typed reader
(messages/config_file.py), then checked (checks.py)."""

from __future__ import annotations

import tomllib

from messages.typed import from_jsonable
from orchestrator.scenario.checks import checked
from orchestrator.scenario.errors import ScenarioError
from orchestrator.scenario.scenario import Scenario
from orchestrator.scenario.schema import SECTIONS


def scenario_from_dict(data: dict) -> Scenario:
    if not isinstance(data, dict):
        raise ScenarioError(f"the scenario must be a table of sections, got {data!r}")
    parts = {}
    for key, value in data.items():
        if key not in SECTIONS:
            raise ScenarioError(f"{key}: unknown section (allowed: {', '.join(sorted(SECTIONS))})")
        if not isinstance(value, dict):
            raise ScenarioError(f"{key}: expected a table, got {value!r}")
        parts[key] = from_jsonable(SECTIONS[key], value, key, ScenarioError)
    return checked(Scenario(**parts))


def load_scenario(path) -> Scenario:
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except OSError as exc:
        raise ScenarioError(f"--scenario: cannot read {path}: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"--scenario: {path} is not valid TOML: {exc}") from None
    except UnicodeDecodeError:
        raise ScenarioError(f"--scenario: {path} is not UTF-8 text (a TOML file is)") from None
    return scenario_from_dict(data)
