"""What the orchestrator hears on the bus: the plant's truths and every node's stats at exit.

The truths give progress and the steps at which scheduled faults fall due (``on_step``); a
truth is taken in lockstep (the next step, or a later one when truths were lost to a router
restart) and anything else is counted as rejected. The plant's notices of faults injected live
go to ``on_injected``. A plant that holds a step for its network faults asks ``on_hold`` to carry
them out and is answered once they are (keys.hold).
"""

from __future__ import annotations

import time
from collections.abc import Callable

from ringmpc.messages import keys
from ringmpc.messages.names import ControlAction, MessageKind
from ringmpc.messages.schemas import Injection, NodeStats, RunControl, Truth
from ringmpc.messages.transport import MAX_AHEAD, Bus, next_event

HOLD = "__hold__"  # the plant's hold queries, as bus events


class Follower:
    def __init__(
        self, run_id: str, on_step: Callable[[int], None],
        on_injected: Callable[[Injection], None] | None = None,
        on_hold: Callable[[int], None] | None = None,
    ):  # fmt: skip
        """``on_hold(k)``: carry out the network faults due at step k, the plant waiting."""
        self.run_id, self.on_step, self.on_injected = run_id, on_step, on_injected
        self.on_hold = on_hold
        self.released: set[int] = set()  # the steps whose holds were carried out
        self.last_truth_step = -1
        self.first_truth_s: float | None = None  # perf_counter when step 0 was seen
        self.stats: dict[str, NodeStats] = {}  # "<role>-<node>" -> its report
        self.truths: dict[int, Truth] = {}  # every step's truth, for a plant that dies

    def subscribe(self, bus: Bus) -> None:
        bus.subscribe(keys.truth(self.run_id), MessageKind.TRUTH)
        bus.subscribe(keys.stats_all(self.run_id), MessageKind.STATS)
        if self.on_injected is not None:
            bus.subscribe(keys.control(self.run_id), MessageKind.CONTROL)
        if self.on_hold is not None:
            bus.declare_query_events(keys.hold(self.run_id), HOLD)

    def pump(self, bus: Bus, timeout_s: float, progress=None) -> None:
        """Take every message that arrives within ``timeout_s`` (then all already queued)."""
        event = next_event(bus, timeout_s)
        while event is not None:
            tag, key, data = event
            if tag == MessageKind.TRUTH:
                self.take_truth(bus, bus.decode(data, Truth, MessageKind.TRUTH), progress)
            elif tag == MessageKind.STATS:
                self.take_stats(bus, key, bus.decode(data, NodeStats, MessageKind.STATS))
            elif tag == MessageKind.CONTROL:
                self.take_control(bus.decode(data, RunControl, MessageKind.CONTROL))
            elif tag == HOLD:
                self.take_hold(data)
            event = next_event(bus, 0.0)

    def take_hold(self, query) -> None:
        """Carry out step k's network faults once (a hold asked again is only answered)."""
        asked = query.payload.to_bytes() if query.payload is not None else b""
        if asked.isdigit():
            k = int(asked)
            if k not in self.released:
                assert self.on_hold is not None  # declared only with one
                self.on_hold(k)
                self.released.add(k)
            query.reply(query.key_expr, asked)
        query.drop()

    def take_truth(self, bus: Bus, msg: Truth | None, progress) -> None:
        if msg is None:
            return
        if self.first_truth_s is None:
            self.first_truth_s = time.perf_counter()
        if 0 < msg.step - self.last_truth_step <= MAX_AHEAD:
            self.truths[msg.step] = msg
            for k in range(self.last_truth_step + 1, msg.step + 1):
                if progress is not None and k > 0:
                    progress(k - 1)
                self.on_step(k)
            self.last_truth_step = msg.step
        elif msg.step != self.last_truth_step:  # not a re-ask
            bus.reject(MessageKind.TRUTH)

    def take_control(self, msg: RunControl | None) -> None:
        """A fault injected live, as the plant accepted it (the rest is the nodes' business)."""
        if msg is not None and msg.action == ControlAction.INJECTED and msg.injection is not None:
            assert self.on_injected is not None  # subscribed only with one
            self.on_injected(msg.injection)

    def take_stats(self, bus: Bus, key: str, msg: NodeStats | None) -> None:
        if msg is None:
            return
        if key == keys.stats(self.run_id, msg.role, msg.node):
            self.stats[f"{msg.role}-{msg.node}"] = msg
        else:  # a node speaks for itself only
            bus.reject(MessageKind.STATS)
