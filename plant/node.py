"""Plant node: the Zenoh adapter of plant.protocol.PlantProtocol (the clock and the truth).

It feeds the protocol the liveliness of the controllers and observers, the commands, the
faults injected live (`ringmpc inject`'s queries) and the time, and puts what the protocol
returns; it also answers the claims of agents started without a satellite. At the end (or on
SIGTERM) it writes the traces and publishes "stop".
"""

from __future__ import annotations

import argparse
import functools
import sys
import threading
import time

import zenoh

from ringmpc.messages import codec, keys
from ringmpc.messages.liveness import Presence
from ringmpc.messages.names import ControlAction, Exit, MessageKind, PlantPhase, Role, RunStatus
from ringmpc.messages.node_args import node_parser
from ringmpc.messages.run_node import client_bus, node_main
from ringmpc.messages.schemas import Command, Injection, InjectReply, NodeStats, RunControl
from ringmpc.messages.signals import StopFlag
from ringmpc.messages.transport import Bus, answered, next_event
from ringmpc.plant.protocol import ASK_AGAIN_S, PlantProtocol, Put, PutHold, PutSense, PutTruth
from ringmpc.plant.spec import PlantNodeConfig, WorldSpec
from ringmpc.plant.trace_file import save_traces

POLL_S = 0.1
CLAIM_HOLD_S = 30.0  # a claimed satellite is reserved this long for its agent's token


class PlantNode:
    """Zenoh adapter of the PlantProtocol, and the claims of anonymous agents."""

    def __init__(
        self, bus: Bus, run: str, spec: WorldSpec, deadline_s: float, ready_s: float,
        live_crashes: bool = True, holds: tuple[int, ...] = (),
    ):  # fmt: skip
        self.bus, self.run, self.spec = bus, run, spec
        self.protocol = PlantProtocol(spec, deadline_s, ready_s, time.perf_counter, live_crashes,
                                      holds)  # fmt: skip
        self.presence = Presence()
        self.alive = self.presence.nodes  # node prefixes (keys.alive) with a live token
        self.claims: dict[int, float] = {}  # satellite -> when it was handed out (monotonic s)
        self.claim_lock = threading.Lock()  # claims are answered on the network thread
        self.claim_count = 0
        self.publish_s: dict[int, float] = {}  # step -> seconds spent putting its messages
        self.injects: zenoh.Queryable | None = None  # the queryable of faults injected live
        self.hold_replies = None  # the orchestrator's answer to the last hold asked

    def declare(self) -> None:
        self.bus.subscribe(keys.command_all(self.run), MessageKind.CMD)
        self.bus.watch_liveliness(keys.alive_all(self.run, Role.AGENT), "alive")
        self.bus.watch_liveliness(keys.alive_all(self.run, Role.CENTRAL), "alive")
        self.bus.watch_liveliness(keys.alive_all(self.run, Role.VIEWER), "alive")
        if self.spec.controller != Role.CENTRAL:
            self.bus.declare_queryable(keys.claim(self.run), self.answer_claim)
        self.injects = self.bus.declare_query_channel(keys.inject(self.run))
        self.bus.declare_token(keys.alive(self.run, Role.PLANT, 0))

    def handle(self, tag: str, key: str, data) -> None:
        if tag == "alive":
            with self.claim_lock:
                node = self.presence.update(key, data)
                role, sat = keys.node_role(node), keys.last_int(node)
                if sat is None:  # a token under no node id names no node
                    return
                self.protocol.on_presence(role, sat, bool(data), node in self.alive)
                if data and role == Role.AGENT:
                    self.claims.pop(sat, None)  # claimed and taken
        elif tag == MessageKind.CMD:
            msg = self.bus.decode(data, Command, MessageKind.CMD)
            if msg is not None:
                self.protocol.on_command(msg, keys.sat_of(key))

    def answer_claim(self, _payload: bytes) -> bytes | None:
        """A satellite for an agent started without --sat: the lowest one with no live agent
        and no claim pending (a claim lapses after CLAIM_HOLD_S, so an orphan is re-claimed)."""
        now = time.monotonic()
        with self.claim_lock:
            taken = {keys.last_int(k) for k in self.alive if "/agent/" in k}
            pending = {s for s, t in self.claims.items() if now - t < CLAIM_HOLD_S}
            free = [
                s for s in self.protocol.plant.active_ids
                if s not in taken and s not in pending and self.claimable(s)
            ]  # fmt: skip
            if not free:
                return None
            self.claims[free[0]] = now
            self.claim_count += 1
            return f"{free[0]} {self.protocol.step}".encode()  # the satellite, and the step

    def claimable(self, sat: int) -> bool:
        """Not a satellite whose agent the schedule crashed for good."""
        return not any(c.sat == sat and c.restart is None for c in self.protocol.events.crashes)

    def put(self, put: Put) -> None:
        if isinstance(put, PutTruth):
            self.bus.put(keys.truth(self.run), put.message)
        elif isinstance(put, PutSense):
            self.bus.put(keys.sense(self.run, put.to), put.message)
        elif isinstance(put, PutHold):
            ask = str(put.step).encode()
            self.hold_replies = self.bus.ask_later(keys.hold(self.run), ask, ASK_AGAIN_S)
        else:
            self.bus.put(keys.control(self.run), put.message, once=True)

    def pump(self, timeout_s: float) -> None:
        event = next_event(self.bus, timeout_s)
        while event is not None:
            self.handle(*event)
            event = next_event(self.bus, 0.0)
        self.take_injections()
        self.take_release()

    def take_release(self) -> None:
        """The orchestrator's answer to a hold: the step whose network faults it carried out."""
        if self.hold_replies is None:
            return
        done, reply = answered(self.hold_replies)
        if done:
            self.hold_replies = None
        if reply is not None and reply.isdigit():
            self.protocol.on_released(int(reply))

    def take_injections(self) -> None:
        """Answer the injections queued, on this thread (the protocol is not thread-safe);
        an accepted one is announced to every node at once."""
        while self.injects is not None and (query := self.injects.try_recv()) is not None:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            notices: list[Put] = []
            try:
                wanted = codec.decode(payload, Injection)
            except codec.DecodeError as exc:
                self.bus.reject(MessageKind.INJECT)
                reply = InjectReply(self.protocol.step, False, f"refused: {exc}")
            else:
                reply, notices = self.protocol.on_inject(wanted)
            query.reply(query.key_expr, codec.encode(reply))
            query.drop()
            for notice in notices:
                self.put(notice)

    def serve(self, stop: StopFlag) -> str:
        protocol = self.protocol
        while True:
            if stop.stopped:
                protocol.stop(
                    RunStatus.ORCHESTRATOR_GONE if stop.parent_gone else RunStatus.INTERRUPTED
                )
            puts = protocol.poll(time.monotonic())
            if puts:
                t0 = time.perf_counter()
                for put in puts:
                    self.put(put)
                step = protocol.step
                self.publish_s[step] = self.publish_s.get(step, 0.0) + time.perf_counter() - t0
            if protocol.phase == PlantPhase.DONE:
                return protocol.status
            until = protocol.wake_at()
            wait = POLL_S if until is None else until - time.monotonic()
            self.pump(min(max(wait, 0.0), POLL_S))

    def counters(self) -> dict:
        claims = {"claims": self.claim_count} if self.claim_count else {}
        return self.protocol.counts | claims | self.bus.counters()

    def finish(self, traces_path: str) -> bool:
        """The traces written (False: the file system refused them, said in one line), then
        the run's stop and the plant's stats, sent whatever became of the traces."""
        protocol = self.protocol
        publish = [self.publish_s.get(k, 0.0) for k in range(protocol.steps_done)]
        meta: dict = protocol.meta() | {"counters": self.counters(), "publish_s": publish}
        try:
            save_traces(protocol.final_traces(), traces_path, meta)
            written = True
        except OSError as exc:  # a full disk: the orchestrator keeps the truths it saw
            print(f"plant: cannot write {traces_path}: {exc.strerror or exc}", file=sys.stderr)
            written = False
        done, status = protocol.steps_done, protocol.status
        stop = RunControl(done, ControlAction.STOP, status)
        self.bus.put(keys.control(self.run), stop, once=True)
        counters = meta["counters"] | {"deadline_misses": int(protocol.missed.sum())}
        stats = NodeStats(done, Role.PLANT, 0, counters)
        self.bus.put(keys.stats(self.run, Role.PLANT, 0), stats, once=True)
        return written


@functools.cache  # built once, by the fork server (orchestrator/swarm/warm.py)
def parser() -> argparse.ArgumentParser:
    return node_parser("python -m ringmpc.plant", __doc__)


def main(argv=None) -> int:
    return node_main(parser(), PlantNodeConfig, start, argv)


def start(config: PlantNodeConfig, args: argparse.Namespace) -> int:
    return run_plant(config, args.run, args.connect)


def run_plant(config: PlantNodeConfig, run: str, connect: str) -> int:
    with client_bus(connect) as (bus, stop):
        node = PlantNode(bus, run, config.world, config.deadline_s, config.ready_s,
                         config.live_crashes, config.holds)  # fmt: skip
        node.declare()
        status: str = RunStatus.FAILED  # or the free-text status serve returns
        try:
            status = node.serve(stop)
        finally:
            if not node.protocol.status:  # an exception: say so in the traces
                node.protocol.status = status
            written = node.finish(config.traces)
    if not written:
        return Exit.FAILED
    return Exit.OK if status == RunStatus.COMPLETE else Exit.INCOMPLETE
