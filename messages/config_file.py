"""A node's typed configuration in a JSON file: written once by whoever launches the node,
read once at its start through the one typed reader (messages/typed.py). A wrong file is one
ConfigError naming the file and the field, never a traceback."""

from __future__ import annotations

import json
from pathlib import Path

from ringmpc.messages.typed import ConfigError, from_jsonable, to_jsonable

__all__ = ["ConfigError", "read_config", "write_config"]


def write_config(path: Path, config) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(to_jsonable(config), indent=2) + "\n")
    return path


def read_config(path: Path, cls):
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"--config {path}: cannot read a JSON config ({exc})") from None
    return from_jsonable(cls, data, f"{Path(path).name}")
