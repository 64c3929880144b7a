"""Act on one child of a running swarm at a given step, from a thread beside ``run_swarm``:
the faults the tests inject from outside (a SIGKILL, a SIGSTOP/SIGCONT)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable


class AtStep(threading.Thread):
    """Once ``swarm`` has seen ``step`` and its child ``name`` is up, ``action(child)`` runs
    once; ``acted_at`` is when (monotonic s), None if it never did within ``timeout_s``."""

    def __init__(self, swarm, step: int, name: str, action: Callable, timeout_s: float = 120.0):
        super().__init__(daemon=True)
        self.swarm, self.step, self.name, self.action = swarm, step, name, action
        self.timeout_s = timeout_s
        self.acted_at: float | None = None

    def run(self) -> None:
        until = time.monotonic() + self.timeout_s
        while time.monotonic() < until:
            child = self.swarm.children.named(self.name)
            if child and self.swarm.last_truth_step >= self.step:
                self.acted_at = time.monotonic()
                self.action(child[0])
                return
            time.sleep(0.01)
