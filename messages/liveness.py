"""Which liveliness tokens are really alive, seen through a router that may restart.

When a client loses its router, Zenoh reports every remote token as gone (within a few ms of
the link loss, sometimes just before the link event itself) and, once reconnected, as back
again (measured with eclipse-zenoh 1.10.2, see docs/ARCHITECTURE.md). A node that believed those
reports would take a router restart for the death of everyone. So a token's loss counts
only once it has lasted ``grace_s`` with the router link up and steady; a loss followed by
the token's return across a router outage is no event at all (with the router steady it is
a new process: an appearance); and after a reconnection every token must show up
again within ``grace_s`` or it is lost (its node died during the outage).

Pure: the caller passes the time (monotonic seconds) and the events, in arrival order.
"""

from __future__ import annotations

import math

from ringmpc.messages import keys

GRACE_S = 0.5


class Liveness:
    def __init__(self, grace_s: float = GRACE_S):
        self.grace_s = grace_s
        self.present: set[str] = set()  # tokens believed alive
        self.tags: dict[str, str] = {}  # token -> the event tag it is reported under
        self.pending: dict[str, float] = {}  # token -> when its loss was reported
        self.link_up = True
        self.link_changed_s = -math.inf  # the last router link loss or return
        self.link_down_s = -math.inf  # the last router link loss
        self.unconfirmed: set[str] = set()  # after a reconnection: not seen again yet
        self.losses = 0  # losses taken back (router artefacts)

    def token(self, tag: str, key: str, up: bool, now_s: float) -> bool:
        """A raw token report; True if the caller should see it (a real appearance)."""
        self.tags[key] = tag
        if up:
            self.unconfirmed.discard(key)
            lost_s = self.pending.pop(key, None)
            if lost_s is not None and self.link_down_s >= lost_s - self.grace_s:
                self.losses += 1
                return False  # it only looked lost: the router went away and came back
            if lost_s is not None:
                return True  # lost and back with the router steady: a new process
            if key in self.present:
                return False
            self.present.add(key)
            return True
        if key in self.present:
            self.pending.setdefault(key, now_s)
        return False

    def link(self, up: bool, now_s: float) -> None:
        """The router link went down (up=False) or came back."""
        if up == self.link_up:
            return
        self.link_up, self.link_changed_s = up, now_s
        if not up:
            self.link_down_s = now_s
        if up:
            self.unconfirmed = set(self.present)

    def poll(self, now_s: float) -> list[tuple[str, str]]:
        """(tag, token) of the tokens whose loss is now certain; they leave ``present``."""
        if not self.link_up or now_s - self.link_changed_s <= self.grace_s:
            return []
        lost = [k for k, t in self.pending.items() if now_s - t > self.grace_s]
        lost += sorted(self.unconfirmed - set(lost))
        self.unconfirmed.clear()
        for key in lost:
            self.pending.pop(key, None)
            self.present.discard(key)
        return [(self.tags[key], key) for key in lost]


class Presence:
    """Which nodes are alive, from their processes' tokens (``<node prefix>/<incarnation>``):
    a node is alive while any of its processes' tokens is (a new process may declare its
    own before its predecessor's loss is certain)."""

    def __init__(self) -> None:
        self.tokens: dict[str, set[str]] = {}  # node prefix -> its processes' live tokens
        self.nodes: set[str] = set()  # node prefixes with a live token

    def update(self, key: str, up: bool) -> str:
        """A (filtered) token report; returns the token's node prefix."""
        node = keys.token_node(key)
        held = self.tokens.setdefault(node, set())
        (held.add if up else held.discard)(key)
        (self.nodes.add if held else self.nodes.discard)(node)
        return node
