"""argparse value types shared by every ``ringmpc`` subcommand (one-line error messages): the
scenario's own (orchestrator/scenario/flag_types.py) and the nodes' (messages/node_args.py),
and the bounds of the commands' own options."""

from __future__ import annotations

import argparse

from ringmpc.messages.node_args import endpoint, id_list  # noqa: F401  (one rule for every node, too)
from ringmpc.orchestrator.scenario.flag_types import integer, number


def at_least(lower: int):
    def parse(text: str) -> int:
        value = integer(text)
        if value < lower:
            raise argparse.ArgumentTypeError(f"must be >= {lower}, got {text!r}")
        return value

    return parse


def seconds(max_s: float):
    """A duration in seconds: finite, > 0 and at most ``max_s``."""

    def parse(text: str) -> float:
        value = number(text)
        if not 0 < value <= max_s:
            raise argparse.ArgumentTypeError(f"must lie in (0, {max_s:g}] seconds, got {text!r}")
        return value

    return parse
