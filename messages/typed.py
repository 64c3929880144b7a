"""The one typed reader of plain data into frozen dataclasses (pure: config_file.py reads and
writes the files).

:func:`from_jsonable` reads a dict (from JSON or TOML) into the dataclass it names, checking
every value against the field's type: the scenario's sections (orchestrator/scenario/load.py),
the study variants and every node's config go through it. Dataclasses nest; tuples and
frozensets travel as lists; an int is taken where a float is declared. A wrong value is one
error naming the field (``where.field``), never a traceback. :func:`to_jsonable` is its
inverse.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import types
import typing


class ConfigError(ValueError):
    pass


def to_jsonable(value):
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: to_jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, frozenset):
        return sorted(to_jsonable(v) for v in value)
    if isinstance(value, tuple | list):
        return [to_jsonable(v) for v in value]
    return value


def _name(tp) -> str:
    return getattr(tp, "__name__", str(tp))


def _scalar(tp, value, where: str, error):
    if tp is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if isinstance(value, bool) != (tp is bool) or not isinstance(value, tp):
        raise error(f"{where}: expected {_name(tp)}, got {value!r}")
    if tp is float and not math.isfinite(value):
        raise error(f"{where}: expected a finite number, got {value!r}")
    return value


def read_value(tp, value, where: str, error=ConfigError):
    """``value`` as type ``tp`` (a dataclass, list[...], tuple[...], frozenset[...], X | None,
    dict, a scalar), or ``error`` naming ``where``."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if dataclasses.is_dataclass(tp):
        return from_jsonable(tp, value, where, error)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        (tp,) = [a for a in args if a is not type(None)]
        return read_value(tp, value, where, error)
    if origin in (list, tuple, frozenset):
        if not isinstance(value, list | tuple):
            item = _name(args[0]) if args else "values"
            raise error(f"{where}: expected a list of {item}, got {value!r}")
        if origin is tuple and args and args[-1] is not Ellipsis:  # a fixed-length tuple
            if len(value) != len(args):
                raise error(f"{where}: expected {len(args)} values, got {value!r}")
            items = [read_value(a, v, f"{where}[{k}]", error) for k, (a, v) in
                     enumerate(zip(args, value, strict=True))]  # fmt: skip
        else:
            items = [read_value(args[0], v, f"{where}[{k}]", error) for k, v in enumerate(value)]
        return items if origin is list else origin(items)
    if tp is dict or origin is dict:
        if not isinstance(value, dict):
            raise error(f"{where}: expected a table, got {value!r}")
        return value
    if tp in (int, float, str, bool):
        return _scalar(tp, value, where, error)
    if isinstance(tp, type) and issubclass(tp, str):  # a StrEnum: its value as read
        return _scalar(str, value, where, error)
    return value  # typing.Any and the like: as given


def from_jsonable(cls, data, where: str, error=ConfigError):
    """A ``cls`` from a table of its fields: unknown fields and missing required ones are
    errors; a field left out takes its default."""
    if not isinstance(data, dict):
        raise error(f"{where}: expected a table of {cls.__name__} fields, got {data!r}")
    hints = field_types(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = [key for key in data if key not in fields]
    if unknown:
        allowed = ", ".join(sorted(fields))
        raise error(f"{where}.{unknown[0]}: unknown field (allowed: {allowed})")
    values = {}
    for name, f in fields.items():
        if name in data:
            values[name] = read_value(hints[name], data[name], f"{where}.{name}", error)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise error(f"{where}.{name}: missing")
    try:
        return cls(**values)
    except (TypeError, ValueError) as exc:
        raise error(f"{where}: {exc}") from None


@functools.cache
def field_types(cls) -> dict:
    """``cls``'s field types, resolved once per process image (typing.get_type_hints costs a
    node about 1 ms per class; a fork server resolves them for its children: resolve_types)."""
    return typing.get_type_hints(cls)


def resolve_types(cls) -> None:
    """Resolve the field types of ``cls`` and of every dataclass nested in it, now."""
    if not (isinstance(cls, type) and dataclasses.is_dataclass(cls)):
        for arg in typing.get_args(cls):
            resolve_types(arg)
        return
    for kind in field_types(cls).values():
        resolve_types(kind)
