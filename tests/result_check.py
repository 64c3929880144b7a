"""What every result.json must be, whatever ended the run: strict JSON (no NaN or Infinity,
which json.dumps writes and other readers refuse) that validates against the shipped schema
(docs/result.schema.json, orchestrator/sim/result_schema.py)."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema

from ringmpc.orchestrator.sim.result_schema import result_schema

VALIDATOR = jsonschema.Draft202012Validator(result_schema())


def _refuse(constant: str):
    raise ValueError(f"result.json holds {constant}, which is not JSON")


def valid_result(path: Path) -> dict:
    """result.json at ``path`` (a file or a run folder), checked; its content."""
    path = path / "result.json" if path.is_dir() else path
    result = json.loads(path.read_text(), parse_constant=_refuse)
    errors = [
        f"{'.'.join(map(str, e.absolute_path)) or '<top>'}: {e.message[:160]}"
        for e in VALIDATOR.iter_errors(result)
    ]
    assert not errors, f"{path} breaks the result schema:\n" + "\n".join(errors)
    return result
