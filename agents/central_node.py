"""Central node (the "ground station" of CentMPC): the Zenoh adapter of
agents.central_protocol.CentralProtocol. Every sensed state in, every command out."""

from __future__ import annotations

import argparse
import functools
import time

from ringmpc.agents.central_protocol import CentralProtocol
from ringmpc.agents.configs import CentralNodeConfig
from ringmpc.agents.protocol import SendCommand
from ringmpc.messages import keys
from ringmpc.messages.names import MessageKind, Role
from ringmpc.messages.node_args import node_parser
from ringmpc.messages.run_node import client_bus, node_main
from ringmpc.messages.schemas import NodeStats, Sensing, Truth
from ringmpc.messages.signals import StopFlag
from ringmpc.messages.transport import Bus, Lifecycle


class CentralNode:
    """Zenoh adapter of one CentralProtocol: decode, feed it with the time, put."""

    def __init__(self, bus: Bus, run: str, config: CentralNodeConfig):
        self.bus, self.run = bus, run
        c = config
        self.protocol = CentralProtocol(c.params, c.neighbors, time.perf_counter, c.planes,
                                        c.onboard)  # fmt: skip
        self.life = Lifecycle(bus, run, step_now=lambda: self.protocol.last_step)

    def declare(self) -> None:
        self.bus.subscribe(keys.sense_all(self.run), MessageKind.SENSE)
        self.bus.subscribe(keys.truth(self.run), MessageKind.TRUTH)
        self.life.declare()
        self.bus.declare_token(keys.alive(self.run, Role.CENTRAL, 0))

    def handle(self, tag: str, key: str, data) -> None:
        if tag == MessageKind.TRUTH:
            msg = self.bus.decode(data, Truth, MessageKind.TRUTH)
            if msg is not None:
                self.protocol.on_truth(msg)
        elif tag == MessageKind.SENSE:
            msg = self.bus.decode(data, Sensing, MessageKind.SENSE)
            if msg is not None:
                self.send(self.protocol.on_sense(msg, keys.sat_of(key), time.monotonic()))

    def decide(self) -> None:
        self.send(self.protocol.poll())

    def send(self, out: list[SendCommand]) -> None:
        for o in out:
            self.bus.put(keys.command(self.run, o.to), o.message)

    def serve(self, stop: StopFlag) -> None:
        self.life.serve(stop, self.handle, self.decide)

    def stats(self) -> NodeStats:
        counters = self.protocol.counts | self.bus.counters(self.protocol.rejected)
        step = max(self.protocol.last_step, 0)
        return NodeStats(step=step, role=Role.CENTRAL, node=0, counters=counters)


@functools.cache  # built once, by the fork server (orchestrator/swarm/warm.py)
def parser() -> argparse.ArgumentParser:
    ap = node_parser("python -m ringmpc.agents --central", __doc__)
    ap.add_argument("--central", action="store_true", required=True)
    return ap


def main(argv=None) -> int:
    return node_main(parser(), CentralNodeConfig, start, argv)


def start(config: CentralNodeConfig, args: argparse.Namespace) -> int:
    return run_central(config, args.run, args.connect)


def run_central(config: CentralNodeConfig, run: str, connect: str) -> int:
    with client_bus(connect) as (bus, stop):
        node = CentralNode(bus, run, config)
        node.declare()
        node.serve(stop)
        bus.put(keys.stats(run, Role.CENTRAL, 0), node.stats(), once=True)
    return 0
