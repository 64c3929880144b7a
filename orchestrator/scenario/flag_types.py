"""The value syntax of the scenario's flags: argparse types with one-line errors. The range
of a value is the schema's to check (one rule per field), not the flag's."""

from __future__ import annotations

import argparse
import math


def integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None


def number(text: str) -> float:
    """A finite number."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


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


def name_list(text: str) -> list[str]:
    """Comma-separated names ("drag,srp"); "off" for an empty list. Which names are allowed
    is the schema's to say."""
    if text.strip() == "off":
        return []
    names = [p.strip() for p in text.split(",")]
    if not all(names):
        raise argparse.ArgumentTypeError(f"must be NAME[,NAME...] or off, got {text!r}")
    return names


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


def number_tuple(counts: tuple[int, ...], meaning: str):
    """Comma-separated finite numbers, as many as one of ``counts``."""

    def parse(text: str) -> list[float]:
        try:
            values = [float(p) for p in text.split(",")]
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {meaning}, got {text!r}") from None
        if len(values) not in counts or not all(map(math.isfinite, values)):
            raise argparse.ArgumentTypeError(f"must be {meaning}, got {text!r}")
        return values

    return parse


def at_step(what: str):
    """WHAT@STEP -> [what, step] (a host's fault: HOST@STEP)."""

    def parse(text: str) -> list[int]:
        head, _, step = text.partition("@")
        try:
            return [int(head), int(step)]
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {what}@STEP, got {text!r}") from None

    return parse


deorbit_spec = at_step("SAT")  # SAT@STEP -> [sat, step]
