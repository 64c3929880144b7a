"""The faults a swarm injects into its own processes, at the step the schedule names.

An agent crash is a SIGKILL (the plant no longer senses it from that step on); with a restart,
a new agent starts at once and answers from the restart step. A router restart SIGKILLs the
router and starts a new one on the same port (Zenoh rebinds; every client reconnects by itself,
and the plant asks again for what was lost). A crash or restart injected live (`ringmpc
inject`) joins the schedule when the plant announces it (plant/injections.py): the crash is
carried out at its step, the restart's agent started at once (the plant waits for its token).
A network fault between hosts (--netns-hosts) is carried out while the plant holds its step
(`held_steps`), so it holds from exactly that step however late the orchestrator follows.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from ringmpc.messages.links import LinkSchedule
from ringmpc.messages.names import InjectAction
from ringmpc.messages.schemas import Injection
from ringmpc.orchestrator.scenario import Built
from ringmpc.orchestrator.swarm.children import RESTARTED, Children
from ringmpc.orchestrator.swarm.netns import NetnsError
from ringmpc.plant.injections import LiveFaults


def held_steps(faults) -> tuple[int, ...]:
    """The steps at which a network fault between hosts falls due (faults.host_*)."""
    steps = {int(first) for _, first, _ in faults.host_outages}
    steps |= {int(last) + 1 for _, _, last in faults.host_outages}
    steps |= {int(d[1]) for d in faults.host_delays} | {int(d[2]) + 1 for d in faults.host_delays}
    steps |= {int(step) for _, step in [*faults.host_unplugs, *faults.host_router_restarts]}
    return tuple(sorted(steps))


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
        self.cluster = None  # --netns-hosts: the hosts (orchestrator/swarm/netns.py Cluster)
        self.host_of_child: Callable = lambda child: 0  # the host a child runs on
        self.host_events: list[dict] = []  # each network fault as done: fault, host, step, when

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

    def host_faults_at(self, k: int) -> None:
        """The network faults between hosts due at step k (faults.host_*), the plant holding k."""
        f, net = self.scenario.faults, self.cluster
        if net is None or self.closed:
            return
        for host, first, last in f.host_outages:
            if k == first:
                self._on_host("link_down", host, k, lambda h=host: net.link_down(h))
            if k == last + 1:
                self._on_host("link_up", host, k, lambda h=host: net.link_up(h))
        for host, first, last, delay_ms in f.host_delays:
            host, first, last = int(host), int(first), int(last)
            if k == first:
                self._on_host("delay", host, k, lambda h=host, ms=delay_ms: net.delay(h, ms))
            if k == last + 1:
                self._on_host("delay_end", host, k, lambda h=host: net.undelay(h))
        for host, step in f.host_unplugs:
            if k == step:
                self._on_host("unplug", host, k, lambda h=host: self.unplug_host(h))
        for host, step in f.host_router_restarts:
            if k == step:
                self._on_host("router_restart", host, k, lambda h=host: self.restart_host_router(h))

    def _on_host(self, fault: str, host: int, k: int, act) -> None:
        """Do one network fault; a failure is recorded with it, not raised (the run goes on)."""
        event = {"fault": fault, "host": host, "step": k, "at_s": time.perf_counter()}
        try:
            act()
        except (NetnsError, OSError) as exc:
            event["error"] = str(exc)
        self.host_events.append(event)

    def unplug_host(self, host: int) -> None:
        """Host ``host`` cut off for good: its processes, which end when they find the plant
        gone, end by the schedule (not a failure of the run; they cannot report)."""
        assert self.cluster is not None
        self.cluster.unplug(host)
        for child in self.children:
            if self.host_of_child(child) == host:
                child.killed = True

    def restart_host_router(self, host: int) -> None:
        """SIGKILL host ``host``'s router and start a new one on its address."""
        ours = [c for c in self.children if c.router and c.name.startswith(f"router-host-{host}")]
        for child in ours:
            if child.running:
                child.kill()
        if ours:  # on its address, in its namespace; a log of its own
            self.children.spawn(f"router-host-{host}-r{len(ours)}", list(ours[-1].proc.args))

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
