"""How a scenario field is declared: once, with everything the tools built from it need.

A section of the scenario (orchestrator/scenario/schema.py), or a plugin controller's options
(agents/api.py ControllerSpec.options), is a frozen dataclass whose fields are declared with
:func:`option`: the default, the unit, the range, the allowed values, the command-line flag
and the help text live in the field's metadata. The loader's checks, the command line's
flags, the JSON Schema and the reference page (orchestrator/scenario/) all read them from
here, so none of them spells an option again. Pure: plain data, no I/O.
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Callable, Iterator
from dataclasses import dataclass

RUN_AND_SWARM = ("run", "swarm")


@dataclass(frozen=True)
class Option:
    """What the tools know of one scenario field (its name and type are the dataclass's)."""

    help: str
    unit: str = ""  # SI, as the field's name says it; "" for none (a count, a name)
    low: float | None = None  # inclusive range
    high: float | None = None
    choices: tuple[str, ...] = ()  # allowed values: of the string, or of each list item
    # more allowed values, found when a value is not among ``choices`` (installed plugins)
    more_choices: Callable[[], tuple[str, ...]] | None = None
    flag: str | None = None  # the command-line flag that sets it; None: the file only
    metavar: str | None = None
    # a flag's own value syntax (e.g. SAT@STEP); default: the field's type
    parse: Callable[[str], object] | None = None
    repeat: bool = False  # the flag may be given again: each adds one item to the list
    commands: tuple[str, ...] = RUN_AND_SWARM  # the subcommands that have the flag
    exclusive: str | None = None  # the flags of one group exclude each other
    # a flag's value also sets other fields of the section: value -> {name: value}
    also_sets: Callable[[object], dict] | None = None
    rule: str = ""  # a rule of its own beyond the range (e.g. "even"), said in the reference


def option(default, help: str, **kw) -> typing.Any:
    """A scenario field: ``default`` (a list is copied for each instance) and its Option."""
    meta = {"option": Option(help=help, **kw)}
    if isinstance(default, list):
        return dataclasses.field(default_factory=lambda: list(default), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


@dataclass(frozen=True)
class Declared:
    """One declared field: ``section.name``, its type, default and Option."""

    section: str
    name: str
    type: object
    default: object
    option: Option

    @property
    def dotted(self) -> str:
        return f"{self.section}.{self.name}"


def section_fields(section: str, cls) -> Iterator[Declared]:
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        default = f.default if f.default_factory is dataclasses.MISSING else f.default_factory()
        if "option" not in f.metadata:
            raise TypeError(f"{section}.{f.name}: declare it with messages.options.option(...)")
        yield Declared(section, f.name, hints[f.name], default, f.metadata["option"])


def item_type(tp) -> object:
    """The type of a list's items (a list of lists: the inner items), else ``tp``."""
    while typing.get_origin(tp) is list:
        (tp,) = typing.get_args(tp)
    return tp


def pick(cls, *sections):
    """A ``cls`` whose fields take the values of the same-named fields of ``sections``."""
    names = {f.name for f in dataclasses.fields(cls)}
    values = {}
    for section in sections:
        for f in dataclasses.fields(section):
            if f.name in names:
                values[f.name] = getattr(section, f.name)
    return cls(**values)
