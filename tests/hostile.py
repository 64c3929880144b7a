"""Hostile payloads for every key kind of the swarm (tests/test_hostile.py).

Each is something a node must reject and count: random bytes, truncated msgpack, a wrong
schema version, NaN / inf, wrong array shapes, another type's message, steps long past or
far ahead of the lockstep, and a sender that is not who the key says. Well-formed messages
inside the lockstep window from an impostor cannot be told apart without authentication:
that is what ``--secure`` (Zenoh users + ACL) is for, and they are not generated here.
"""

from __future__ import annotations

import msgpack
import numpy as np

from ringmpc.messages import codec
from ringmpc.messages.schemas import (
    SCHEMA_VERSION,
    Command,
    NeighborPlan,
    NodeStats,
    RunControl,
    Sensing,
    Truth,
)

HORIZON = 64


def valid(kind: str, step: int, sat: int, other: int, ids) -> object:
    """A well-formed message of ``kind`` for satellite ``sat`` (``other``: a second id)."""
    x = np.zeros(6)
    if kind == "sense":
        return Sensing(step, sat, x, (other,), np.zeros((1, 6)))
    if kind == "plan":
        return NeighborPlan(step, other, np.zeros((HORIZON, 6)))
    if kind == "cmd":
        return Command(step, sat, np.zeros(3), 0.0, 1e-4, "clarabel")
    if kind == "truth":
        return Truth(step, 0.0, tuple(ids), np.zeros((len(ids), 6)), np.zeros((len(ids), 6)))
    if kind == "control":
        return RunControl(step, "stop")
    return NodeStats(step, "agent", sat, {"steps": 1})


ANOTHER_TYPE = {
    "sense": "truth", "plan": "cmd", "cmd": "plan", "truth": "sense", "control": "stats",
    "stats": "control",
}  # fmt: skip
MUTATIONS = (
    "random", "truncated", "version", "nan", "inf", "shape", "type", "stale", "future",
    "spoofed",
)  # fmt: skip
ARRAY_FIELD = {"sense": "own", "plan": "states", "cmd": "accel_rtn_m_s2", "truth": "eci_m"}


def _body(message) -> dict:
    return msgpack.unpackb(codec.encode(message), raw=False)


def _pack(body: dict) -> bytes:
    return msgpack.packb(body, use_bin_type=True)


def payload(kind, mutation, rng, step, sat, other, ids) -> bytes:
    """One hostile payload for a key of ``kind`` addressed to / about ``sat`` at ``step``."""
    if mutation == "random":
        return rng.bytes(int(rng.integers(0, 300)))
    message = valid(kind, step, sat, other, ids)
    if mutation == "truncated":
        data = codec.encode(message)
        return data[: int(rng.integers(1, len(data)))]
    if mutation == "type":
        return codec.encode(valid(ANOTHER_TYPE[kind], step, sat, other, ids))
    body = _body(message)
    if mutation == "version":
        body["v"] = SCHEMA_VERSION + int(rng.integers(1, 100))
    elif mutation in ("nan", "inf"):
        bad = np.nan if mutation == "nan" else np.inf * rng.choice([-1.0, 1.0])
        field = ARRAY_FIELD.get(kind)
        if field is None:  # control and stats carry no floats: a NaN step instead
            body["step"] = float(bad)
        else:
            values = np.frombuffer(body[field], dtype="<f8").copy()
            values[int(rng.integers(0, values.size))] = bad
            body[field] = values.tobytes()
    elif mutation == "shape":
        field = ARRAY_FIELD.get(kind)
        if field is None:
            body["step"] = [step]
        else:
            body[field] = body[field][: -8 * int(rng.integers(1, 4))]
    elif mutation == "stale":
        body["step"] = int(rng.integers(0, max(step - 10, 1)))
    elif mutation == "future":
        body["step"] = step + 1000 + int(rng.integers(0, 10**6))
    elif mutation == "spoofed":  # the payload names somebody the key does not
        field = {"sense": "sat", "plan": "sender", "cmd": "sat", "stats": "node"}.get(kind)
        if field is not None:
            body[field] = other if kind != "plan" else sat
        elif kind == "truth":
            body["step"] = step + 1000  # the plant's own key: a forged step is the spoof
        else:
            body["action"] = "start"
    return _pack(body)
