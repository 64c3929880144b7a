"""The scenario file's JSON Schema (draft 2020-12), made from the schema: what `ringmpc
schema` prints and scenarios/scenario.schema.json holds, for editors that complete and check
TOML against it (Taplo, VS Code's Even Better TOML). The rules across fields are the loader's
alone; the editor sees each field's type, range, allowed values, default and help."""

from __future__ import annotations

import json
import typing

from orchestrator.scenario.checks import DECLARED
from orchestrator.scenario.options import Declared
from orchestrator.scenario.schema import SECTIONS

SCHEMA_ID = "https://ringmpc.invalid/scenario.schema.json"  # a name, not a place to fetch
SCALARS = {int: "integer", float: "number", str: "string", bool: "boolean"}


def _type_schema(tp, d: Declared) -> dict:
    if typing.get_origin(tp) is list:
        (item,) = typing.get_args(tp)
        return {"type": "array", "items": _type_schema(item, d)}
    out: dict = {"type": SCALARS[tp]}
    o = d.option
    if o.choices:
        out["enum"] = list(o.choices)
    if o.low is not None:
        out |= {"minimum": o.low, "maximum": o.high}
    return out


def field_schema(d: Declared) -> dict:
    o = d.option
    unit = f" [{o.unit}]" if o.unit else ""
    flag = f" (flag {o.flag})" if o.flag else ""
    return _type_schema(d.type, d) | {
        "description": f"{o.help}{unit}{flag}",
        "default": d.default,
    }


def scenario_json_schema() -> dict:
    sections: dict[str, dict] = {}
    for d in DECLARED:
        sections.setdefault(d.section, {})[d.name] = field_schema(d)
    properties = {}
    for name, fields in sections.items():
        cls = SECTIONS[name]
        properties[name] = {
            "type": "object",
            "description": " ".join((cls.__doc__ or name).split()),
            "properties": fields,
            "additionalProperties": False,
        }
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": SCHEMA_ID,
        "title": "ringmpc scenario",
        "description": "A ringmpc scenario file (TOML); every field defaults to the paper's "
        "Table 1. Reference: docs/SCENARIO.md.",
        "type": "object",
        "properties": properties,
        "additionalProperties": False,
    }


def schema_text() -> str:
    return json.dumps(scenario_json_schema(), indent=2) + "\n"
