"""The parser every ``ringmpc`` subcommand is built with, and how a command reports failure."""

from __future__ import annotations

import argparse
import sys

from ringmpc.messages.names import Exit


class OneLineParser(argparse.ArgumentParser):
    """argparse that reports errors as one line (no usage dump) and exits with status 2."""

    def error(self, message: str):  # noqa: D102 - argparse hook
        self.exit(Exit.USAGE, f"{self.prog}: error: {message}\n")


def fail(command: str, message: str) -> int:
    """One line on stderr naming the command; the usage status for the caller to return."""
    print(f"ringmpc {command}: error: {message}", file=sys.stderr)
    return Exit.USAGE
