"""Act on one child of a running swarm at a given step, from a thread beside ``run_swarm``:
the faults the tests inject from outside (a SIGKILL, a SIGSTOP/SIGCONT)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from tests.result_check import valid_result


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


def run_beside(swarm, thread: threading.Thread, join_s: float = 5.0, stop=None) -> dict:
    """``run_swarm`` with ``thread`` started beside it (the result.json it wrote checked
    against the schema, tests/result_check.py); afterwards ``stop()`` (if given), the
    thread joined, and every process of the run killed, whatever happened."""
    from ringmpc.orchestrator.swarm.supervisor import run_swarm
    from tests.test_swarm import kill_all, processes_with

    thread.start()
    try:
        result = run_swarm(swarm.scenario, swarm.out_dir, swarm.options, swarm=swarm)
        # whatever the thread did to the run, its result.json is whole and as the schema says
        assert valid_result(swarm.out_dir) == result
        return result
    finally:
        if stop is not None:
            stop()
        thread.join(join_s)
        kill_all(processes_with(swarm.run_id))
