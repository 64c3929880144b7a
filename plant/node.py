"""Plant node: owns the clock and the truth, in lockstep with the agents over Zenoh.

Start-up: wait until every expected controller's liveliness token is visible (they declare
their subscriptions first), then per step k: publish the truth and each satellite's sensing,
wait for the step-k commands up to a deadline (a missing one is zero thrust, counted),
integrate Ts. At the end (or on SIGTERM) publish "stop" and write the traces.
"""

from __future__ import annotations

import argparse
import json
import threading
import time
from dataclasses import dataclass, field

import numpy as np
import zenoh

from messages import keys
from messages.liveness import Presence
from messages.schemas import Command, NodeStats, RunControl, Sensing, Truth
from messages.signals import StopFlag
from messages.transport import Bus, client_config, next_event
from plant.dynamics import IntegratorSettings
from plant.events import RunEvents
from plant.orbit import ReferenceOrbit
from plant.record import Traces
from plant.trace_file import save_traces
from plant.world import Plant, ring_plant

POLL_S = 0.1
ASK_AGAIN_S = 1.0  # no new command for this long: publish the step again (lost to a router
# restart, say); nodes that answered resend their answers, receivers keep one per step
CLAIM_HOLD_S = 30.0  # a claimed satellite is reserved this long for its agent's token


@dataclass(frozen=True)
class WorldSpec:
    """What the plant needs: the orbit, the ring, the clock. JSON on the command line."""

    orbit: dict  # ReferenceOrbit fields
    dt_s: float
    satellites: int
    survivors: list[int]
    steps: int
    per_side: int  # satellites sensed on each side
    integrator: dict  # IntegratorSettings fields
    controller: str  # who answers: "central" for CentMPC, else one agent per satellite
    observers: tuple[str, ...] = ()  # roles that should be listening before step 0 ("viewer")
    # once the controllers are ready, how long step 0 waits for the observers: an observer is
    # never the critical path, so one that failed to start cannot hold the run
    observer_grace_s: float = 10.0
    events: dict = field(default_factory=dict)  # plant.events.RunEvents as JSON

    def plant(self) -> Plant:
        return ring_plant(
            ReferenceOrbit(**self.orbit),
            self.dt_s,
            self.satellites,
            self.survivors,
            IntegratorSettings(**self.integrator),
        )


class PlantNode:
    def __init__(self, bus: Bus, run: str, spec: WorldSpec, deadline_s: float, ready_s: float):
        self.bus, self.run, self.spec = bus, run, spec
        self.deadline_s, self.ready_s = deadline_s, ready_s
        self.plant = spec.plant()
        self.ids = list(self.plant.ids)
        self.col = {sat: c for c, sat in enumerate(self.ids)}
        self.traces = Traces(self.ids, spec.steps)
        self.presence = Presence()
        self.alive = self.presence.nodes  # node prefixes (keys.alive) with a live token
        self.claims: dict[int, float] = {}  # satellite -> when it was handed out (monotonic s)
        self.claim_lock = threading.Lock()  # claims are answered on the network thread
        self.commands: dict[int, Command] = {}
        self.step = 0
        self.steps_done = 0
        self.step_wall_s: list[float] = []
        self.phase_s: list[tuple[float, float, float]] = []  # publish, wait, integrate
        self.missed = np.zeros(len(self.ids), dtype=int)  # deadline misses per satellite
        self.counts = {"late_commands": 0, "foreign_commands": 0, "unexpected_commands": 0}
        self.events = RunEvents.from_json(spec.events)
        self.token_step: dict[int, int] = {}  # agent -> the plant's step when its token appeared
        self.sent_to: set[int] = set()  # satellites sent this step's sensing (their commands due)
        self.step_puts: list[tuple[str, object]] = []  # this step's truth and sensing
        self.announce: list[tuple[str, object]] = []  # this step's deorbit notice
        self.rejoined_sats: list[int] = []  # restarted agents that answered at their step

    def controller_tokens(self) -> set[str]:
        if self.spec.controller == "central":
            return {keys.alive(self.run, "central", 0)}
        return {keys.alive(self.run, "agent", sat) for sat in self.ids}

    def observer_tokens(self) -> set[str]:
        return {keys.alive(self.run, role, 0) for role in self.spec.observers}

    def declare(self) -> None:
        self.bus.subscribe(keys.command_all(self.run), "cmd")
        self.bus.watch_liveliness(keys.alive_all(self.run, "agent"), "alive")
        self.bus.watch_liveliness(keys.alive_all(self.run, "central"), "alive")
        self.bus.watch_liveliness(keys.alive_all(self.run, "viewer"), "alive")
        if self.spec.controller != "central":
            self.bus.declare_queryable(keys.claim(self.run), self.answer_claim)
        self.bus.declare_token(keys.alive(self.run, "plant", 0))

    def handle(self, tag: str, key: str, data) -> None:
        if tag == "alive":
            with self.claim_lock:
                node = self.presence.update(key, data)
                sat = keys.last_int(node)
                if data and "/agent/" in node:
                    self.claims.pop(sat, None)  # claimed and taken
                    self.token_step[sat] = self.step
        elif tag == "cmd":
            msg = self.bus.decode(data, Command, "cmd")
            if msg is None:
                return
            if keys.sat_of(key) != msg.sat or msg.sat not in self.col:
                self.counts["foreign_commands"] += 1
            elif msg.step != self.step:
                self.counts["late_commands"] += 1
            elif msg.sat not in self.sent_to:  # crashed or deorbited by the schedule, or joining
                self.counts["unexpected_commands"] += 1
            else:
                self.commands[msg.sat] = msg

    def answer_claim(self, _payload: bytes) -> bytes | None:
        """A satellite for an agent started without --sat: the lowest one with no live agent
        and no claim pending (a claim lapses after CLAIM_HOLD_S, so an orphan is re-claimed)."""
        now = time.monotonic()
        with self.claim_lock:
            taken = {keys.last_int(k) for k in self.alive if "/agent/" in k}
            pending = {s for s, t in self.claims.items() if now - t < CLAIM_HOLD_S}
            free = [
                s for s in self.plant.active_ids
                if s not in taken and s not in pending and self.claimable(s)
            ]  # fmt: skip
            if not free:
                return None
            self.claims[free[0]] = now
            self.counts["claims"] = self.counts.get("claims", 0) + 1
            return f"{free[0]} {self.step}".encode()  # the satellite, and where the run is

    def claimable(self, sat: int) -> bool:
        """Not a satellite whose agent the schedule crashed for good."""
        return not any(c.sat == sat and c.restart is None for c in self.events.crashes)

    def pump(self, timeout_s: float) -> None:
        event = next_event(self.bus, timeout_s)
        while event is not None:
            self.handle(*event)
            event = next_event(self.bus, 0.0)

    def wait_ready(self, stop: StopFlag) -> bool:
        """Every controller's token (up to ready_s), then the observers' (a grace more)."""
        if not self.wait_for(self.controller_tokens(), self.ready_s, stop):
            return False
        observers = self.observer_tokens()
        if not self.wait_for(observers, self.spec.observer_grace_s, stop) and not stop.stopped:
            self.counts["observers_missing"] = len(observers - self.alive)
        return not stop.stopped

    def wait_for(self, tokens: set[str], timeout_s: float, stop: StopFlag) -> bool:
        until = time.monotonic() + timeout_s
        while not stop.stopped and time.monotonic() < until:
            if tokens <= self.alive:
                return True
            self.pump(POLL_S)
        return tokens <= self.alive

    def publish_step(self) -> np.ndarray:
        """The truth (ring members only) and each answering satellite's sensing."""
        k, plant = self.step, self.plant
        cyl = plant.cylindrical()
        self.traces.record_truth(k, cyl, plant.state_eci, plant.active)
        self.step_puts = [*self.announce, (keys.truth(self.run), self.truth_message(cyl))]
        due = self.awaited()
        self.sent_to = set()
        for sat, seen in plant.sensing_from(cyl, self.spec.per_side).items():
            if not self.events.controlled(sat, k):
                continue  # a crashed agent gets nothing until its restart step
            rows = [self.col[j] for j in seen]
            sensing = Sensing(k, sat, cyl[self.col[sat]], tuple(seen), cyl[rows].reshape(-1, 6))
            self.step_puts.append((keys.sense(self.run, sat), sensing))
            if sat in due:
                self.sent_to.add(sat)
        for key, message in self.step_puts:
            self.bus.put(key, message)
        return cyl

    def truth_message(self, cyl: np.ndarray) -> Truth:
        on = self.plant.active
        ring = tuple(self.plant.active_ids)
        return Truth(self.step, self.plant.t_s, ring, self.plant.state_eci[on], cyl[on])

    def awaited(self) -> set[int]:
        """Satellites whose controller is alive: a dead agent's satellite is not waited for."""
        if self.spec.controller == "central":
            return set(self.ids) if keys.alive(self.run, "central", 0) in self.alive else set()
        return {s for s in self.ids if keys.alive(self.run, "agent", s) in self.alive}

    def apply_events(self, stop: StopFlag) -> None:
        """Step k's scheduled deorbits (announced, so the agent leaves) and restarts (the
        new agent's token is awaited, so it answers from exactly this step)."""
        k = self.step
        gone = self.events.deorbits_at(k)
        for sat in gone:
            self.plant.deorbit(sat)
        self.announce = []  # published again with the step's sensing when it is re-asked
        if gone:
            self.announce = [(keys.control(self.run), RunControl(k, "deorbit", "", tuple(gone)))]
        restarting = self.events.restarts_at(k)
        until = time.monotonic() + self.ready_s
        while restarting and not stop.stopped and time.monotonic() < until:
            if all(self.rejoined(sat) for sat in restarting):
                break
            self.pump(POLL_S)
        back = [sat for sat in restarting if self.rejoined(sat)]
        self.rejoined_sats += back
        missed = len(restarting) - len(back)
        self.counts["restarts_missed"] = self.counts.get("restarts_missed", 0) + missed

    def rejoined(self, sat: int) -> bool:
        """An agent for ``sat`` is alive whose token appeared after the crash."""
        crash = self.events.crash_of(sat)
        token = keys.alive(self.run, "agent", sat)
        return token in self.alive and self.token_step.get(sat, -1) >= crash.step

    def collect(self, stop: StopFlag) -> None:
        """Wait for the commands of the satellites sent sensing whose agent still lives."""
        until = time.monotonic() + self.deadline_s
        heard, asked = len(self.commands), time.monotonic()
        while not stop.stopped and not (self.sent_to & self.awaited()) <= set(self.commands):
            now = time.monotonic()
            if until - now <= 0:
                break
            if len(self.commands) > heard:
                heard, asked = len(self.commands), now
            elif now - asked > min(ASK_AGAIN_S, self.deadline_s / 3):
                self.counts["asked_again"] = self.counts.get("asked_again", 0) + 1
                for key, message in self.step_puts:
                    self.bus.put(key, message)
                asked = now
            self.pump(min(until - now, POLL_S))

    def apply(self) -> None:
        k, step_time = self.step, 0.0
        for sat, col in self.col.items():
            cmd = self.commands.get(sat)
            if cmd is None:
                # zero thrust: the row stays zero, path "missing"; a miss if it was due
                self.missed[col] += self.plant.active[col] and self.events.controlled(sat, k)
                continue
            self.traces.record_command(
                k, col, cmd.accel_m_s2, cmd.setpoint_theta_rad, cmd.solve_s, cmd.qp_path,
                cmd.plans_missing,
            )  # fmt: skip
            step_time = (
                max(step_time, cmd.solve_s)
                if self.spec.controller == "central"
                else step_time + cmd.solve_s
            )
        self.traces.step_solve_s[k] = step_time
        self.plant.advance(self.traces.accel[k])

    def serve(self, stop: StopFlag) -> str:
        if not self.wait_ready(stop):
            return "interrupted" if stop.stopped else "not ready"
        for k in range(self.spec.steps):
            t0 = time.perf_counter()
            self.step, self.commands = k, {}
            self.apply_events(stop)
            self.publish_step()
            t1 = time.perf_counter()
            self.collect(stop)
            if stop.stopped:
                return "interrupted"
            t2 = time.perf_counter()
            self.apply()
            t3 = time.perf_counter()
            self.steps_done = k + 1
            self.step_wall_s.append(t3 - t0)
            self.phase_s.append((t1 - t0, t2 - t1, t3 - t2))
        self.step = self.spec.steps
        cyl = self.plant.cylindrical()
        self.traces.record_truth(self.step, cyl, self.plant.state_eci, self.plant.active)
        self.bus.put(keys.truth(self.run), self.truth_message(cyl))
        return "complete"

    def finish(self, status: str, traces_path: str) -> None:
        done = self.steps_done
        if done < self.spec.steps:  # keep what was simulated: truth up to the last full step
            self.traces = self.traces.truncated(done)
            cyl, eci = self.plant.cylindrical(), self.plant.state_eci
            self.traces.record_truth(done, cyl, eci, self.plant.active)
        meta = {
            "status": status,
            "steps_completed": done,
            "deadline_misses": self.missed.tolist(),
            "rejoined": self.rejoined_sats,
            "step_wall_s": self.step_wall_s,
            "phase_s": self.phase_s,
            "rhs_evaluations": self.plant.rhs_evaluations,
            "counters": self.counts | self.bus.counters(),
        }
        save_traces(self.traces, traces_path, meta)
        self.bus.put(keys.control(self.run), RunControl(done, "stop", status))
        counters = meta["counters"] | {"deadline_misses": int(self.missed.sum())}
        self.bus.put(keys.stats(self.run, "plant", 0), NodeStats(done, "plant", 0, counters))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m plant", description=__doc__)
    ap.add_argument("--run", required=True)
    ap.add_argument("--connect", required=True)
    ap.add_argument("--world", required=True, help="WorldSpec as JSON")
    ap.add_argument("--traces", required=True, help="where to write the traces (.npz)")
    ap.add_argument("--deadline-s", type=float, default=30.0, help="wait for commands, per step")
    ap.add_argument("--ready-s", type=float, default=120.0, help="wait for all controllers")
    args = ap.parse_args(argv)
    run = keys.check_run(args.run)
    spec = WorldSpec(**json.loads(args.world))
    stop = StopFlag().install()
    with zenoh.open(client_config(args.connect)) as session:
        bus = Bus(session)
        try:
            node = PlantNode(bus, run, spec, args.deadline_s, args.ready_s)
            node.declare()
            status = "failed"
            try:
                status = node.serve(stop)
            finally:
                node.finish(status, args.traces)
        finally:
            bus.close()
    return 0 if status == "complete" else 3
