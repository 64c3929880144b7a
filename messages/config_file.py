"""A node's typed configuration in a JSON file: written once by whoever launches the node,
read once at its start, validated against the dataclass it names.

Frozen dataclasses nest (an agent's config holds its MpcParams and LinkFaults); a class with
``to_json``/``from_json`` of its own (LinkFaults) uses them. Tuples travel as lists. A wrong
file is one ConfigError naming the file and the field, never a traceback.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import typing
from pathlib import Path


class ConfigError(ValueError):
    pass


def to_jsonable(value):
    if hasattr(value, "to_json"):
        return value.to_json()
    if dataclasses.is_dataclass(value):
        return {f.name: to_jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, tuple | list):
        return [to_jsonable(v) for v in value]
    return value


def from_jsonable(cls, data, where: str):
    if hasattr(cls, "from_json"):
        return cls.from_json(data)
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a table of {cls.__name__} fields")
    hints = field_types(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"{where}.{unknown[0]}: unknown field (allowed: {', '.join(fields)})")
    values = {}
    for name, f in fields.items():
        if name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(f"{where}.{name}: missing")
            continue
        kind = hints[name]
        value = data[name]
        if dataclasses.is_dataclass(kind) or hasattr(kind, "from_json"):
            value = from_jsonable(kind, value, f"{where}.{name}")
        elif typing.get_origin(kind) is tuple and isinstance(value, list):
            value = tuple(value)
        values[name] = value
    try:
        return cls(**values)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: {exc}") from None


@functools.cache
def field_types(cls) -> dict:
    """``cls``'s field types, resolved once per process image (typing.get_type_hints costs a
    node about 1 ms per class; a fork server resolves them for its children: resolve_types)."""
    return typing.get_type_hints(cls)


def resolve_types(cls) -> None:
    """Resolve the field types of ``cls`` and of every dataclass nested in it, now."""
    if hasattr(cls, "from_json") or not dataclasses.is_dataclass(cls):
        return
    for kind in field_types(cls).values():
        resolve_types(kind)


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
