"""The faults a swarm injects into its own processes, at the step the schedule names.

An agent crash is a SIGKILL (the plant no longer senses it from that step on); with a restart,
a new agent starts at once and answers from the restart step. A router restart SIGKILLs the
router and starts a new one on the same port (Zenoh rebinds; every client reconnects by itself,
and the plant asks again for what was lost).
"""

from __future__ import annotations

from collections.abc import Callable

from ringmpc.orchestrator.scenario import Built
from ringmpc.orchestrator.swarm.children import RESTARTED, Children


class FaultInjector:
    def __init__(
        self,
        run: Built,
        children: Children,
        start_router: Callable[[], None],
        restarted_agent_args: Callable[[int, int], list[str]],
    ):
        self.scenario, self.children = run.scenario, children
        self.start_router, self.restarted_agent_args = start_router, restarted_agent_args
        self.events = run.events
        self.crashed: dict[int, int] = {}  # sat -> the step its agent was SIGKILLed
        self.router_restarts = 0
        self.closed = False  # the run is closing: nothing more is injected

    def at_step(self, k: int) -> None:
        if self.closed:
            return
        if k in self.scenario.faults.router_restarts:
            self.restart_router()
        for sat in self.events.crashes_at(k):
            self.children.kill_running(f"agent-{sat}")
            self.crashed[sat] = k
            crash = self.events.crash_of(sat)
            if crash.restart is not None:
                args = self.restarted_agent_args(sat, crash.restart)
                self.children.spawn(f"agent-{sat}{RESTARTED}", args)

    def restart_router(self) -> None:
        self.children.kill_routers()
        self.router_restarts += 1
        self.start_router()
