"""The scenario's one error: its message is the one line the user reads."""

from __future__ import annotations


class ScenarioError(ValueError):
    """A bad scenario value; ``str()`` is the one-line message for the user, naming the field
    and what is allowed."""
