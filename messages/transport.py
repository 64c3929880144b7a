"""Zenoh sessions and a counted publish/subscribe shell shared by every node.

Facts this module is built on (measured with eclipse-zenoh 1.10.2, docs/ARCHITECTURE.md):
sessions are always closed (an open callback subscriber hangs interpreter exit); multicast
scouting is off and endpoints are explicit loopback ones; puts go through declared
publishers, one per key (the router then routes from its cache: a plain ``session.put`` cost
it 1 ms of CPU per message at 1500 agents, docs/SCALING.md), except under ``--secure``, where
a declared publisher never hears of its subscribers and drops everything; a declared
publisher can miss a subscriber that appeared within ~1 ms, which the lockstep survives (the
readiness barrier comes after every subscription, and the plant asks again after
ASK_AGAIN_S); callbacks only push into a queue, the node's main thread does the work;
lockstep traffic uses congestion control BLOCK so nothing is dropped silently.
"""

from __future__ import annotations

import json
import math
import os
import queue
import secrets
import socket
import time

import zenoh

from ringmpc.messages import codec, keys
from ringmpc.messages.liveness import Liveness
from ringmpc.messages.names import ControlAction, MessageKind, Role
from ringmpc.messages.procfs import process_usage
from ringmpc.messages.schemas import MAX_AHEAD, RunControl


def free_loopback_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _config(
    mode: str, endpoints_key: str, endpoints: list[str], extra: dict | None
) -> zenoh.Config:
    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps(mode))
    cfg.insert_json5(endpoints_key, json.dumps(endpoints))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    # Shared memory is on by default in Zenoh 1.x, and our puts (bytes) never use it; but each
    # session's SHM segment then lands in the router's memory: 750 MiB PSS for 38 clients on
    # the paper's scenario, 39 MiB without (and an agent 42 -> 13 MiB; docs/PERFORMANCE.md).
    cfg.insert_json5("transport/shared_memory/enabled", "false")
    for key, value in (extra or {}).items():
        cfg.insert_json5(key, json.dumps(value))
    return cfg


def router_config(listen: str, extra: dict | None = None) -> zenoh.Config:
    """A router listening on one endpoint, e.g. ``tcp/127.0.0.1:7447``."""
    cfg = _config("router", "listen/endpoints", [listen], extra)
    cfg.insert_json5("scouting/gossip/enabled", "false")
    # Zenoh's default is 1000 client sessions; a shell's hosted agents each have one
    cfg.insert_json5("transport/unicast/max_sessions", json.dumps(ROUTER_MAX_SESSIONS))
    return cfg


ROUTER_MAX_SESSIONS = 20_000


ENV_LIVENESS_GRACE_S = "RINGMPC_LIVENESS_GRACE_S"  # a node's Liveness grace (a mesh's longer)
ENV_USER = "RINGMPC_ZENOH_USER"  # --secure: this node's Zenoh user (messages/security.py)
ENV_PASSWORD = "RINGMPC_ZENOH_PASSWORD"


def client_config(connect: str, extra: dict | None = None) -> zenoh.Config:
    """A client of one router; waits up to 20 s for it (containers may start in any order).
    With RINGMPC_ZENOH_USER and RINGMPC_ZENOH_PASSWORD in the environment it authenticates
    as that user (``--secure``); keys given in ``extra`` win over the environment."""
    base = {
        "connect/timeout_ms": 20000,
        # After a router restart a client reconnects within period_max_ms of the new router
        # listening (measured: 40-150 ms with these, up to 1 s with 100/1000).
        "connect/retry": {
            "period_init_ms": 50,
            "period_max_ms": 200,
            "period_increase_factor": 2,
        },
    }
    user, password = os.environ.get(ENV_USER), os.environ.get(ENV_PASSWORD)
    if user and password:
        base["transport/auth/usrpwd/user"] = user
        base["transport/auth/usrpwd/password"] = password
    return _config("client", "connect/endpoints", [connect], base | (extra or {}))


PUBLISHERS_KEPT = 4096  # a plant's sensing keys for thousands of satellites, an agent's few


LINGER_S = 0.1  # a bus's close waits this long after its last put (Bus.close)


class Bus:
    """One node's view of the swarm: counted puts, queued subscriptions, liveliness."""

    def __init__(
        self,
        session: zenoh.Session,
        events: queue.SimpleQueue | None = None,
        publishers: bool | None = None,
    ):
        """``events``: another bus's queue, to share its session's event loop
        (agents/host_node.py). ``publishers``: put through declared publishers; None: unless
        the session authenticates from the environment (``--secure``: under the access
        list a declared publisher never learns of its subscribers and drops every put)."""
        if publishers is None:
            publishers = not (os.environ.get(ENV_USER) and os.environ.get(ENV_PASSWORD))
        self.declared = publishers
        self.session = session
        self.events = queue.SimpleQueue() if events is None else events  # (tag, key, bytes)
        self.sent_messages = 0
        self.sent_bytes = 0
        self._last_put_s: float | None = None  # monotonic, for close's linger
        self.received_messages = 0
        self.rejected: dict[str, int] = {}
        self._keep: list = []  # declared entities, undeclared on close
        self._publishers: dict[str, zenoh.Publisher] = {}  # by key, oldest first
        # token reports filtered through router restarts; in a mesh of routers a restarted
        # router brings the other hosts' tokens back only once it has rejoined the mesh
        grace = os.environ.get(ENV_LIVENESS_GRACE_S, "")
        self.liveness = Liveness(float(grace)) if grace else Liveness()
        self._token_tags: set[str] = set()
        self._ready: list = []  # confirmed token losses waiting to be handed out
        self.link_events = 0  # router link losses and returns seen
        self.incarnation = "i" + secrets.token_hex(6)  # this process, in its token keys

    def put(self, key: str, message, once: bool = False) -> None:
        """``once``: a key put on once or rarely (stats, controls): a plain put, not a
        publisher declared for it (a publisher just declared may not know its subscribers
        yet: measured, 1505 hosted agents' stats were half lost that way)."""
        payload = codec.encode(message)
        if self.declared and not once:
            self.publisher(key).put(payload)
        else:
            self.session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)
        self.sent_messages += 1
        self.sent_bytes += len(payload)
        self._last_put_s = time.monotonic()

    def publisher(self, key: str) -> zenoh.Publisher:
        """A declared publisher per key, kept (the newest PUBLISHERS_KEPT): the router then
        routes a declared resource from its cache instead of matching every put's key against
        every subscription (measured: 1 ms of router CPU a message at 1500 agents;
        docs/SCALING.md)."""
        pub = self._publishers.pop(key, None)
        if pub is None:
            if len(self._publishers) >= PUBLISHERS_KEPT:
                oldest = next(iter(self._publishers))
                self._publishers.pop(oldest).undeclare()
            pub = self.session.declare_publisher(
                key, congestion_control=zenoh.CongestionControl.BLOCK
            )
        self._publishers[key] = pub  # last: the most recently used
        return pub

    def subscribe(self, key: str, tag: str) -> None:
        """Samples on ``key`` arrive in ``events`` as (tag, key, bytes)."""
        events = self.events

        def on_sample(sample: zenoh.Sample) -> None:
            events.put((tag, str(sample.key_expr), sample.payload.to_bytes()))

        # indirect=False: run on the network thread (no hop through a Python thread); the
        # callback only enqueues, so it never holds the network up.
        handler = zenoh.handlers.Callback(on_sample, indirect=False)
        self._keep.append(self.session.declare_subscriber(key, handler))

    def watch_liveliness(self, key: str, tag: str) -> None:
        """Token appearances (history included) arrive as (tag, key, True), losses as False."""
        events = self.events

        def on_token(sample: zenoh.Sample) -> None:
            events.put((tag, str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT))

        handler = zenoh.handlers.Callback(on_token, indirect=False)
        sub = self.session.liveliness().declare_subscriber(key, handler, history=True)
        self._keep.append(sub)
        if not self._token_tags:
            self.watch_router()
        self._token_tags.add(tag)

    def watch_router(self) -> None:
        """Router link losses and returns arrive as (LINK, zid, up): see messages.liveness."""
        events = self.events

        def on_transport(event) -> None:
            events.put((LINK, str(event.transport.zid), event.kind == zenoh.SampleKind.PUT))

        handler = zenoh.handlers.Callback(on_transport, indirect=False)
        listener = self.session.info.declare_transport_events_listener(handler, history=False)
        self._keep.append(listener)

    def declare_queryable(self, key: str, answer) -> None:
        """``answer(payload bytes) -> reply bytes or None`` runs on the network thread."""

        def on_query(query: zenoh.Query) -> None:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            reply = answer(payload)
            if reply is None:
                query.reply_err(b"no satellite to claim")
            else:
                query.reply(query.key_expr, reply)

        handler = zenoh.handlers.Callback(on_query, indirect=False)
        self._keep.append(self.session.declare_queryable(key, handler))

    def declare_query_events(self, key: str, tag: str) -> None:
        """Queries on ``key`` arrive as (tag, key, query) events, to be answered by the
        node's own loop (``query.reply``, then ``query.drop()``)."""
        events = self.events

        def on_query(query: zenoh.Query) -> None:
            events.put((tag, str(query.key_expr), query))

        handler = zenoh.handlers.Callback(on_query, indirect=False)
        self._keep.append(self.session.declare_queryable(key, handler))

    def declare_query_channel(self, key: str) -> zenoh.Queryable:
        """A queryable whose queries wait in a channel (``try_recv``) for the node's own
        loop to answer: for protocols that are not thread-safe."""
        queryable = self.session.declare_queryable(key)
        self._keep.append(queryable)
        return queryable

    def ask(self, key: str, payload: bytes, timeout_s: float) -> bytes | None:
        """One query; the first successful reply's bytes, or None."""
        for reply in self.session.get(key, payload=payload, timeout=timeout_s):
            if reply.ok is not None:
                return reply.ok.payload.to_bytes()
        return None

    def ask_later(self, key: str, payload: bytes, timeout_s: float):
        """One query, not waited for: its replies as they come (:func:`answered`)."""
        return self.session.get(key, payload=payload, timeout=timeout_s)

    def declare_token(self, key: str, answers_from: int = 0) -> None:
        """``key`` (keys.alive) plus this process's incarnation: a restarted node's token is
        a new one, never mistaken for its predecessor's return after a router outage.
        ``answers_from`` > 0: the step it answers from, in the token (keys.token_answers_from).
        """
        token = f"{key}/{self.incarnation}"
        if answers_from > 0:
            token += f"{keys.FROM_STEP}{answers_from}"
        self._keep.append(self.session.liveliness().declare_token(token))

    def decode(self, payload: bytes, expect: type, tag: str):
        """Decode or count the rejection under ``tag``; returns None when rejected."""
        self.received_messages += 1
        try:
            return codec.decode(payload, expect)
        except codec.DecodeError:
            self.reject(tag)
            return None

    def reject(self, tag: str) -> None:
        """Count a message refused under ``tag`` (a MessageKind)."""
        self.rejected[tag] = self.rejected.get(tag, 0) + 1

    def counters(self, rejected_by_protocol: dict | None = None, usage: dict | None = None) -> dict:
        """What went through this bus; ``rejected_by_protocol``: the node's own refusals,
        counted with the bus's decode failures; ``usage``: the process's, if already read."""
        rejected = dict(self.rejected)
        for tag, n in (rejected_by_protocol or {}).items():
            rejected[tag] = rejected.get(tag, 0) + n
        return {
            "messages_sent": self.sent_messages,
            "bytes_sent": self.sent_bytes,
            "messages_received": self.received_messages,
            "rejected": rejected,
            "link_events": self.link_events,  # router link losses and returns
            **(usage or process_usage()),
        }

    def linger_left_s(self, now: float, linger_s: float = LINGER_S) -> float:
        """How long a close at ``now`` (monotonic s) waits for the last put to leave: what is
        left of ``linger_s`` since it, nothing when there was none."""
        if self._last_put_s is None:
            return 0.0
        return max(linger_s - (now - self._last_put_s), 0.0)

    def close(self, linger_s: float = LINGER_S) -> None:
        """Undeclare everything; first give the last put ``linger_s`` to leave (a session
        closed right after a put can lose it, measured: the plant's final truth, now and then).
        A bus that put nothing for that long closes at once (the orchestrator's, at its end)."""
        time.sleep(self.linger_left_s(time.monotonic(), linger_s))
        for entity in [*reversed(self._keep), *self._publishers.values()]:
            try:
                entity.undeclare()
            except Exception:  # already gone with a closed session
                pass
        self._keep.clear()
        self._publishers.clear()


LINK = "__link__"


def answered(replies) -> tuple[bool, bytes | None]:
    """(finished, the first successful reply's bytes) of a query from :meth:`Bus.ask_later`,
    without waiting: (False, None) while it may still be answered."""
    try:
        reply = replies.try_recv()
    except zenoh.ZError:  # closed: every reply came, or the query timed out
        return True, None
    if reply is None or reply.ok is None:
        return False, None
    return True, reply.ok.payload.to_bytes()


def next_event(bus: Bus, timeout_s: float):
    """The next (tag, key, data) or None after timeout_s. Token reports come filtered
    through ``bus.liveness``: an appearance once, a loss once it is certain."""
    until = time.monotonic() + max(timeout_s, 0.0)
    liveness = bus.liveness
    while True:
        now = time.monotonic()
        # a loss to confirm only when one is pending (a lockstep node asks ~6 times a step)
        if not bus._ready and (liveness.pending or liveness.unconfirmed):
            bus._ready = [(tag, key, False) for tag, key in liveness.poll(now)]
        if bus._ready:
            return bus._ready.pop(0)
        try:
            if timeout_s <= 0.0:  # draining: no timed wait
                event = bus.events.get_nowait()
            else:  # wake up in time to confirm a pending token loss
                wait = min(until - now, liveness.grace_s / 2) if liveness.pending else until - now
                event = bus.events.get(timeout=max(wait, 0.0))
        except queue.Empty:
            if time.monotonic() >= until:
                return None
            continue
        tag = event[0]
        if tag == LINK:
            bus.link_events += 1
            bus.liveness.link(event[2], time.monotonic())
        elif tag in bus._token_tags:
            if bus.liveness.token(tag, event[1], event[2], time.monotonic()):
                return event
        else:
            return event


POLL_S = 0.1  # how often a waiting node looks at its stop flag
# A node behind the plant (it missed deadlines) skips ahead to the newest step; a message this
# many steps ahead of a node's newest is refused as impossible (or hostile).


PLANT_QUIET_S = 2.0  # the plant's token gone: its run is over once nothing of it came this long
ROUTER_GONE_S = 30.0  # a node's own router away this long: the run is over for it


class Lifecycle:
    """When a node's run is over: the plant said "stop", or its token vanished after being seen
    and nothing of the plant has come since for PLANT_QUIET_S. The second condition is for a
    mesh of routers: a restarted router may bring the data back before the plant's token
    (measured: a restarted host's agents otherwise took the plant for gone, and ended, while
    its sensing still came; docs/DEPLOY.md)."""

    def __init__(self, bus: Bus, run: str, sat: int | None = None, step_now=None, on_injected=None):
        self.bus, self.run, self.sat = bus, run, sat
        self.step_now = step_now  # () -> the node's last step: a control for another is refused
        self.on_injected = on_injected  # (Injection) -> None: a fault injected live (viewer)
        self.plant_seen = False
        self.stopping = False
        self.deorbited_at: int | None = None  # the step the plant said this satellite left
        self.plant_lost_s: float | None = None  # when the plant's token vanished (monotonic s)
        self.heard_s = -math.inf  # the last message of the plant (its sensing, its truth)

    def declare(self) -> None:
        self.bus.subscribe(keys.control(self.run), MessageKind.CONTROL)
        self.bus.watch_liveliness(keys.alive_all(self.run, Role.PLANT), Role.PLANT)

    def handle(self, tag: str, data) -> bool:
        """Consume a lifecycle event; False for anything else."""
        if tag == Role.PLANT:
            self.plant_seen |= data
            if data:
                self.plant_lost_s = None
            elif self.plant_seen and self.plant_lost_s is None:
                self.plant_lost_s = time.monotonic()
            self.check(time.monotonic())
        elif tag in (MessageKind.SENSE, MessageKind.TRUTH):
            self.heard(time.monotonic())
            return False  # the node's to handle
        elif tag == MessageKind.CONTROL:
            msg = self.bus.decode(data, RunControl, MessageKind.CONTROL)
            if msg is not None and self.step_now is not None:
                if not self.step_now() <= msg.step <= self.step_now() + MAX_AHEAD:
                    self.bus.reject(MessageKind.CONTROL)
                    return True
            self.stopping |= msg is not None and msg.action == ControlAction.STOP
            injected = msg is not None and msg.action == ControlAction.INJECTED
            if injected and msg.injection is not None and self.on_injected is not None:
                self.on_injected(msg.injection)
            if msg is not None and msg.action == ControlAction.DEORBIT and self.sat in msg.sats:
                self.stopping, self.deorbited_at = True, msg.step
        else:
            return False
        return True

    def heard(self, now_s: float) -> None:
        """A message of the plant came (a host's agents: any of their sensings)."""
        self.heard_s = now_s

    def check(self, now_s: float) -> None:
        """The plant's token gone and nothing of it since for PLANT_QUIET_S: the run is over
        (the plant's message just before its token went does not count against it). While
        this node's own router is away it can hear nothing, so nothing counts but the time it
        has been away (ROUTER_GONE_S); after it came back the quiet counts from then, not from
        the plant's last message (measured: under load a host's agents otherwise ended while
        their restarted router was rejoining the mesh)."""
        link = self.bus.liveness
        if not link.link_up:
            self.stopping |= now_s - link.link_changed_s > ROUTER_GONE_S
        elif self.plant_lost_s is not None and link.link_changed_s > self.heard_s:
            self.stopping |= now_s - max(self.plant_lost_s, link.link_changed_s) > PLANT_QUIET_S
        elif self.plant_lost_s is not None:
            since = max(self.plant_lost_s, self.heard_s)
            quiet_before = self.heard_s < self.plant_lost_s - PLANT_QUIET_S  # silent already
            self.stopping |= quiet_before or now_s - since > PLANT_QUIET_S

    def serve(self, stop, handle, after=None) -> None:
        """Until stopped: hand every event to ``handle(tag, key, data)``, then call ``after()``."""
        while not (stop.stopped or self.stopping):
            event = next_event(self.bus, POLL_S)
            while event is not None:  # drain before acting
                if not self.handle(event[0], event[2]):
                    handle(*event)
                event = next_event(self.bus, 0.0)
            self.check(time.monotonic())
            if after is not None:
                after()

    def drain(self, handle) -> None:
        """Hand every event already queued to ``handle`` (after a stop)."""
        event = next_event(self.bus, 0.0)
        while event is not None:
            if not self.handle(event[0], event[2]):
                handle(*event)
            event = next_event(self.bus, 0.0)
