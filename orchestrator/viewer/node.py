"""Viewer node: the one swarm process that imports Rerun (it costs ~80 MB a process).

It subscribes to the truth and (DMPC-IS) the plans on the inter-satellite links, and logs them
with :class:`orchestrator.viewer.ring_view.RingLogger`. A step's commands are logged when the
next truth arrives with them (the plant's truth carries what it applied over the step before),
so a command that never came in time counts as a deadline miss.
"""

from __future__ import annotations

import argparse

import numpy as np

from ringmpc.messages import keys
from ringmpc.messages.links import LinkSchedule
from ringmpc.messages.names import MessageKind, Role
from ringmpc.messages.node_args import node_parser
from ringmpc.messages.run_node import client_bus, node_main
from ringmpc.messages.schemas import Injection, NeighborPlan, NodeStats, Truth
from ringmpc.messages.signals import StopFlag
from ringmpc.messages.transport import MAX_AHEAD, Bus, Lifecycle
from ringmpc.orchestrator.viewer.observer import ViewerNodeConfig
from ringmpc.orchestrator.viewer.ring_view import RingLogger, open_recording
from ringmpc.plant.events import RunEvents
from ringmpc.plant.injections import LiveFaults
from ringmpc.plant.orbit import ReferenceOrbit
from ringmpc.plant.shell import Shell


class ViewerNode:
    def __init__(self, bus: Bus, run: str, view: RingLogger, steps: int):
        self.bus, self.run, self.view = bus, run, view
        self.steps = steps  # the last truth (step == steps) has no commands
        self.truth: Truth | None = None  # the latest step's truth, awaiting its commands
        self.plans: dict[int, dict[int, np.ndarray]] = {}  # step -> sender -> states
        self.plans_logged = -1  # plans of steps up to this one are in the recording
        self.life = Lifecycle(bus, run, step_now=self.current_step, on_injected=self.injected)
        self.counts = {"truths": 0, "commands": 0, "plans": 0}
        # faults injected live: the links' schedule as the plant applies them (the lines'
        # colors), from the run's own (plant/injections.py)
        self.launched = view.faults
        schedule = LinkSchedule.of(view.faults)  # only applied here: no satellite count needed
        self.live = LiveFaults(schedule, RunEvents(), steps, satellites=0, local=True)

    def injected(self, injection: Injection) -> None:
        """A fault the plant accepted live: an event on the timeline at its step, and the
        links' colors from then on."""
        self.live.apply(injection)
        self.view.faults = self.live.schedule.onto(self.launched)
        self.view.log_injection(injection)
        self.counts["injections"] = self.counts.get("injections", 0) + 1

    def declare(self, plans: bool) -> None:
        self.bus.subscribe(keys.truth(self.run), MessageKind.TRUTH)
        if plans:
            self.bus.subscribe(keys.plans_every(self.run), MessageKind.PLAN)
        self.life.declare()
        self.bus.declare_token(keys.alive(self.run, Role.VIEWER, 0))

    def flush_step(self, applied: Truth | None = None) -> None:
        """Log the pending step's commands as the next truth, ``applied``, says the plant
        applied them (missing ones as zero thrust; None: the run ended before it came)."""
        truth = self.truth
        if truth is None or truth.step >= self.steps:
            return
        # Plans come from the agents, the truth from the plant: a plan may arrive after the
        # next truth. A step's plans are logged once all are in, or one step late at most.
        for step in sorted(s for s in self.plans if s < truth.step):
            self.log_plans(step)
        if applied is None or applied.step != truth.step + 1:
            return
        ids, on = self.view.ids, self.ring_mask(truth)
        m = len(ids)
        accel, setpoint = np.zeros((m, 3)), np.full(m, np.nan)
        col = {sat: c for c, sat in enumerate(ids)}
        rows = [col[sat] for sat in applied.applied_ids]
        accel[rows], setpoint[rows] = (
            applied.applied_accel_rtn_m_s2,
            applied.applied_setpoint_theta_rad,
        )
        logged = on[rows].sum() if rows else 0
        missing = int(on.sum()) - int(logged)
        self.counts["commands"] += len(rows)
        _eci, cyl = self.full_rows(truth)
        self.view.log_commands(
            truth.step, accel, setpoint, cyl[:, 1], applied.applied_solve_s,
            applied.applied_fallbacks, missing, on,
        )  # fmt: skip

    def fits(self, truth: Truth) -> bool:
        """Lockstep: a later step (or the same again), of known satellites."""
        last = -1 if self.truth is None else self.truth.step
        ahead = truth.step - last
        known = set(self.view.ids)
        return (
            0 <= ahead <= MAX_AHEAD and set(truth.ids) <= known and set(truth.applied_ids) <= known
        )

    def current_step(self) -> int:
        return -1 if self.truth is None else self.truth.step

    def ring_mask(self, truth: Truth) -> np.ndarray:
        """Who is in the ring, in the logger's id order (the truth holds ring members only)."""
        present = set(truth.ids)
        return np.array([sat in present for sat in self.view.ids], dtype=bool)

    def full_rows(self, truth: Truth) -> tuple[np.ndarray, np.ndarray]:
        """The truth's (eci, cyl) spread over the logger's ids; absent rows are zero."""
        col = {sat: c for c, sat in enumerate(self.view.ids)}
        rows = [col[sat] for sat in truth.ids]
        eci, cyl = np.zeros((len(col), 6)), np.zeros((len(col), 6))
        eci[rows], cyl[rows] = truth.eci_m, truth.cyl
        return eci, cyl

    def log_plans(self, step: int) -> None:
        self.view.log_plans(step, self.plans.pop(step, {}))
        self.plans_logged = max(self.plans_logged, step)

    def handle(self, tag: str, key: str, data) -> None:
        if tag == MessageKind.TRUTH:
            msg = self.bus.decode(data, Truth, MessageKind.TRUTH)
            if msg is not None and not self.fits(msg):
                self.bus.reject(MessageKind.TRUTH)
            elif msg is not None and (self.truth is None or msg.step > self.truth.step):
                self.flush_step(msg)
                self.truth = msg
                eci, cyl = self.full_rows(msg)
                self.view.log_truth(msg.step, eci, cyl, self.ring_mask(msg))
                self.view.log_links(msg.step, eci, msg.links)
                self.counts["truths"] += 1
        elif tag == MessageKind.PLAN:
            msg = self.bus.decode(data, NeighborPlan, MessageKind.PLAN)
            if msg is None:
                return
            known = msg.sender == keys.sat_of(key) and msg.sender in self.view.ids
            if not known or msg.step > self.current_step():  # nobody plans ahead of the truth
                self.bus.reject(MessageKind.PLAN)
                return
            # A resent plan comes again: keep the first.
            fresh = msg.step > self.plans_logged
            if fresh and msg.sender not in self.plans.get(msg.step, {}):
                self.plans.setdefault(msg.step, {})[msg.sender] = msg.states
                self.counts["plans"] += 1
                expected = len(self.truth.ids) if self.truth is not None else -1
                if len(self.plans[msg.step]) == expected and msg.step == self.plans_logged + 1:
                    self.log_plans(msg.step)

    def serve(self, stop: StopFlag) -> None:
        self.life.serve(stop, self.handle)
        self.life.drain(self.handle)  # what is already here is recorded, not lost


def main(argv=None) -> int:
    parser = node_parser("python -m ringmpc.orchestrator.viewer.node", __doc__)
    return node_main(parser, ViewerNodeConfig, start, argv, one_blas_thread=False)


def start(config: ViewerNodeConfig, args: argparse.Namespace) -> int:
    return run_viewer(config, args.run, args.connect)


def run_viewer(config: ViewerNodeConfig, run: str, connect: str) -> int:
    world = config.world
    ref = ReferenceOrbit(**world.orbit)
    rec = open_recording(run, config.save, config.grpc_url)
    shell = Shell(**world.shell) if world.shell else None
    view = RingLogger(rec, ref, world.dt_s, shell, config.faults, config.link_round)
    deorbited = sorted(set(range(world.satellites)) - set(world.survivors))
    view.log_static(world.satellites, world.survivors, deorbited)
    with client_bus(connect) as (bus, stop):
        try:
            node = ViewerNode(bus, run, view, world.steps)
            node.declare(config.plans)
            node.serve(stop)
            node.flush_step()
            for step in sorted(node.plans):  # the last step's late plans
                node.log_plans(step)
            bus.put(
                keys.stats(run, Role.VIEWER, 0),
                NodeStats(0, Role.VIEWER, 0, node.counts | bus.counters()),
                once=True,
            )
        finally:
            rec.flush()
            rec.disconnect()
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
