"""The faults a swarm injects into its own processes, at the step the schedule names.

An agent crash is a SIGKILL (the plant no longer senses it from that step on); with a restart,
a new agent starts at once and answers from the restart step. A router restart SIGKILLs the
router and starts a new one on the same port (Zenoh rebinds; every client reconnects by itself,
and the plant asks again for what was lost). A crash or restart injected live (`ringmpc
inject`) joins the schedule when the plant announces it (plant/injections.py): the crash is
carried out at its step, the restart's agent started at once (the plant waits for its token).
"""

from __future__ import annotations

from collections.abc import Callable

from ringmpc.messages.links import LinkSchedule
from ringmpc.messages.names import InjectAction
from ringmpc.messages.schemas import Injection
from ringmpc.orchestrator.scenario import Built
from ringmpc.orchestrator.swarm.children import RESTARTED, Children
from ringmpc.plant.injections import LiveFaults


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
        # the plant's checks were passed: here the injections are only applied
        steps, sats = run.scenario.run.steps, run.scenario.ring.satellites
        self.live = LiveFaults(LinkSchedule.of(run.links), run.events, steps, sats, True)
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

    def on_injected(self, injection: Injection) -> None:
        """A fault the plant accepted live: a crash or restart joins the schedule; a restart
        of an agent already killed starts its successor now."""
        if self.closed or injection.action not in (InjectAction.CRASH, InjectAction.RESTART):
            return
        self.live.apply(injection)
        self.events = self.live.events
        sat = injection.sats[0]
        if injection.action == InjectAction.RESTART and sat in self.crashed:
            args = self.restarted_agent_args(sat, injection.step)
            self.children.spawn(f"agent-{sat}{RESTARTED}", args)
