"""argparse value types shared by every ``ringmpc`` subcommand (one-line error messages)."""

from __future__ import annotations

import argparse
import math

from ringmpc.messages.node_args import endpoint, id_list  # noqa: F401  (one rule for every node, too)


def integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None


def at_least(lower: int):
    def parse(text: str) -> int:
        value = integer(text)
        if value < lower:
            raise argparse.ArgumentTypeError(f"must be >= {lower}, got {text!r}")
        return value

    return parse


def number(text: str) -> float:
    """A finite number; its range is the scenario's to check (one rule per field)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


def seconds(max_s: float):
    """A duration in seconds: finite, > 0 and at most ``max_s``."""

    def parse(text: str) -> float:
        value = number(text)
        if not 0 < value <= max_s:
            raise argparse.ArgumentTypeError(f"must lie in (0, {max_s:g}] seconds, got {text!r}")
        return value

    return parse


def crash_spec(text: str) -> list[int]:
    """SAT@STEP or SAT@STEP:RESTART -> [sat, step] or [sat, step, restart]."""
    try:
        sat, _, when = text.partition("@")
        step, _, restart = when.partition(":")
        spec = [int(sat), int(step)] + ([int(restart)] if restart else [])
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"must be SAT@STEP or SAT@STEP:RESTART_STEP, got {text!r}"
        ) from None
    return spec


def int_tuple(count: str, meaning: str):
    """Comma-separated integers: exactly ``count`` of them ("4") or at least ("3+")."""

    def parse(text: str) -> list[int]:
        try:
            values = [int(p) for p in text.split(",")]
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {meaning}, got {text!r}") from None
        n = int(count.rstrip("+"))
        if len(values) < n or (not count.endswith("+") and len(values) != n):
            raise argparse.ArgumentTypeError(f"must be {meaning}, got {text!r}")
        return values

    return parse


def deorbit_spec(text: str) -> list[int]:
    """SAT@STEP -> [sat, step]."""
    sat, _, step = text.partition("@")
    try:
        return [int(sat), int(step)]
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be SAT@STEP, got {text!r}") from None
