"""The command line's reference page (docs/CLI.md), made from the parser itself: every
command, its usage, and every option with its default and help. The built-in options only,
as docs/SCENARIO.md has the built-in fields only: a plugin's flags are listed by
`ringmpc controllers`."""

from __future__ import annotations

import argparse

HEAD = """# The command line

Generated from the parser (`ringmpc docs --cli-reference`; a test keeps this page equal to
it). Every scenario flag is also a field of the scenario file ([reference](SCENARIO.md)); bad
input exits with status 2 and one line on stderr naming the option.
"""


def _cell(text: str) -> str:
    return " ".join(str(text).split()).replace("|", "\\|")


def _option_row(action: argparse.Action) -> str:
    flags = ", ".join(f"`{f}`" for f in action.option_strings) or f"`{action.dest}`"
    if action.metavar is not None:
        value = str(action.metavar)
    elif action.choices is not None:
        value = "{" + ",".join(map(str, action.choices)) + "}"
    elif action.nargs == 0:
        value = ""
    else:
        value = action.dest.upper()
    default = action.default
    shown = (
        "" if default in (None, False, [], "", argparse.SUPPRESS) or action.nargs == 0 else default
    )
    return f"| {flags} | {_cell(value)} | {_cell(shown)} | {_cell(action.help or '')} |"


def _subcommands(parser: argparse.ArgumentParser):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help for a in action._choices_actions}
            for name, sub in action.choices.items():
                yield name, helps.get(name, ""), sub


def _command(name: str, summary: str, parser: argparse.ArgumentParser, skip: set[str]) -> list[str]:
    out = ["", f"## `{name}`", ""]
    if summary:
        out += [summary[0].upper() + summary[1:] + ".", ""]
    description = " ".join((parser.description or "").split())
    if description and description != summary:
        out += [description, ""]
    # a synopsis, not argparse's usage: that of run's hundred flags is a page long (and
    # Python 3.11's formatter fails on it, with its mutually exclusive groups)
    positionals = [
        str(a.metavar or a.dest) for a in parser._actions
        if not a.option_strings and not isinstance(a, argparse._SubParsersAction)
    ]  # fmt: skip
    nested = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    usage = " ".join([name, *(["COMMAND"] if nested else []), *positionals, "[options]"])
    out += ["```", usage, "```", ""]
    rows = [
        _option_row(a) for a in parser._actions
        if not isinstance(a, (argparse._HelpAction, argparse._SubParsersAction))
        and not set(a.option_strings) & skip
    ]  # fmt: skip
    if rows:
        out += ["| option | value | default | meaning |", "|---|---|---|---|", *rows]
    for sub_name, sub_summary, sub in _subcommands(parser):
        out += _command(f"{name} {sub_name}", sub_summary or "", sub, skip)
    return out


def plugin_flags() -> set[str]:
    from ringmpc.orchestrator.scenario.plugins import plugin_declared

    return {d.option.flag for d in plugin_declared() if d.option.flag}


def cli_reference(parser: argparse.ArgumentParser) -> str:
    """The page for ``parser``, `ringmpc`'s (orchestrator/cli/main.py build_parser)."""
    skip = plugin_flags()
    out = [HEAD]
    for name, summary, sub in _subcommands(parser):
        out += _command(f"ringmpc {name}", summary or "", sub, skip)
    return "\n".join(out) + "\n"
