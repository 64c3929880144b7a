"""The command line's scenario flags, made from the schema: each flag is a field's, named and
explained where the field is declared (schema.py). A flag given overrides the scenario file;
an error about its field names the flag too."""

from __future__ import annotations

import argparse
from pathlib import Path

from ringmpc.messages.options import Declared, item_type
from ringmpc.orchestrator.scenario.checks import DECLARED
from ringmpc.orchestrator.scenario.errors import ScenarioError
from ringmpc.orchestrator.scenario.flag_types import integer, number
from ringmpc.orchestrator.scenario.load import load_scenario, scenario_from_dict
from ringmpc.orchestrator.scenario.plugins import plugin_declared
from ringmpc.orchestrator.scenario.presets import PRESETS
from ringmpc.orchestrator.scenario.scenario import Scenario


def flagged(command: str) -> list[Declared]:
    """The fields with a flag on ``command`` ("run" or "swarm"), in schema order."""
    declared = (*DECLARED, *plugin_declared())  # a plugin's options have flags too
    return [d for d in declared if d.option.flag and command in d.option.commands]


def dest(d: Declared) -> str:
    assert d.option.flag, "a field with a flag (flagged)"
    return d.option.flag[2:].replace("-", "_")


def _help(d: Declared) -> str:
    o = d.option
    default = "" if d.default in ([], "") else f", default {d.default}"
    unit = f" ({o.unit})" if o.unit else ""
    return f"{d.dotted}{unit}: {o.help}{default}"


def add_scenario_flags(p: argparse.ArgumentParser, command: str) -> None:
    """Add ``command``'s scenario flags (and --scenario) to ``p``."""
    groups: dict[str, argparse._MutuallyExclusiveGroup] = {}
    for d in flagged(command):
        o = d.option
        target: argparse._ActionsContainer = p
        if o.exclusive:
            target = groups.setdefault(o.exclusive, p.add_mutually_exclusive_group())
        kw: dict = {"dest": dest(d), "help": _help(d), "metavar": o.metavar}
        if o.choices and o.more_choices is None and not isinstance(d.default, list):
            kw |= {"choices": [str(c) for c in o.choices], "metavar": None}
        elif o.choices and not isinstance(d.default, list):  # the scenario checks the name
            kw |= {"metavar": "{" + ",".join(map(str, o.choices)) + ",...}"}
        elif o.parse is not None:
            kw["type"] = o.parse
        elif item_type(d.type) is str:  # a path or a name, checked with its field
            kw["type"] = str
        else:
            kw["type"] = integer if item_type(d.type) is int else number
        if o.repeat:
            kw["action"] = "append"
        assert o.flag, "flagged() keeps the fields with a flag"
        target.add_argument(o.flag, **kw)
    p.add_argument(
        "--scenario", type=Path, metavar="FILE.toml", help="scenario file; flags override it"
    )
    p.add_argument(
        "--preset", choices=list(PRESETS), help="a study's recommended settings under the file's "
        "and the flags' own (ringmpc presets); replaces the file's preset",
    )  # fmt: skip


def base_scenario(path=None, preset: str | None = None) -> Scenario:
    """What the flags apply to: the scenario file at ``path`` (``preset`` replacing its own),
    or the defaults under ``preset``."""
    if path is not None:
        return load_scenario(path, preset)
    return scenario_from_dict({"preset": preset}) if preset is not None else Scenario()


def scenario_from_args(args) -> Scenario:
    """The scenario file (or the defaults) with the flags given applied; ScenarioError names
    the flag and its field."""
    scenario = base_scenario(args.scenario, getattr(args, "preset", None))
    changes: dict[str, object] = {}
    for d in flagged(args.command):
        value = getattr(args, dest(d), None)
        if value is None:
            continue
        changes[d.dotted] = value
        if d.option.also_sets:
            changes |= {f"{d.section}.{k}": v for k, v in d.option.also_sets(value).items()}
    try:
        if changes:
            scenario = scenario.with_fields(changes)
    except ScenarioError as exc:
        raise ScenarioError(flag_named(str(exc), args.command)) from None
    return scenario


def flag_named(message: str, command: str) -> str:
    """Name the flag as well as the field, since the user typed the flag."""
    for d in flagged(command):
        if message.startswith(d.dotted + ":"):
            return f"{d.option.flag} ({d.dotted}){message[len(d.dotted) :]}"
    return message
