"""The one place that calls msgpack. Decoding validates everything and never crashes.

Wire format: a msgpack map {"v": SCHEMA_VERSION, "t": type tag, ...fields}; float64 arrays
travel as raw little-endian bytes with their shape implied by the schema (and checked).
"""

from __future__ import annotations

import math
import struct
from dataclasses import fields
from typing import cast

import msgpack
import numpy as np

from ringmpc.messages.links import LINK_COLUMNS, LinkSchedule
from ringmpc.messages.names import NODE_ROLES, QP_PATHS, ControlAction, InjectAction, MessageKind
from ringmpc.messages.schemas import (
    CONTROL_ACTIONS,
    MESSAGE_TYPES,
    NOW,
    SCHEMA_VERSION,
    TYPE_TAGS,
    Command,
    CoopRound,
    Injection,
    InjectReply,
    NeighborPlan,
    NodeStats,
    PluginRound,
    RunControl,
    Sensing,
    Truth,
)

MAX_ROWS = 100_000  # no message carries more rows than this (guards against huge payloads)


class DecodeError(ValueError):
    """A rejected message; ``str()`` says why in one line."""


_FIELD_NAMES = {kind: tuple(f.name for f in fields(kind)) for kind in TYPE_TAGS}


def _pack_value(value):
    if isinstance(value, np.ndarray):
        return np.ascontiguousarray(value, dtype="<f8").tobytes()
    if isinstance(value, tuple):
        return list(value)
    if isinstance(value, LinkSchedule):  # [cuts, partitions, windows], rows as lists
        return [[list(row) for row in rows] for rows in (value.cuts, value.partitions,
                                                          value.windows)]  # fmt: skip
    if isinstance(value, Injection):
        return {name: _pack_value(getattr(value, name)) for name in _FIELD_NAMES[Injection]}
    return value


def encode(message) -> bytes:
    kind = type(message)
    body = {"v": SCHEMA_VERSION, "t": TYPE_TAGS[kind]}
    for name in _FIELD_NAMES[kind]:
        body[name] = _pack_value(getattr(message, name))
    return msgpack.packb(body, use_bin_type=True)


# Field checks -------------------------------------------------------------------------


def _int(body, name, lower=0):
    value = body.get(name)
    if not isinstance(value, int) or isinstance(value, bool) or value < lower:
        raise DecodeError(f"{name}: expected an integer >= {lower}, got {value!r:.40}")
    return value


def _float(body, name):
    value = body.get(name)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise DecodeError(f"{name}: expected a finite number, got {value!r:.40}")
    return float(value)


def _str(body, name, allowed=None):
    value = body.get(name)
    if not isinstance(value, str) or (allowed is not None and value not in allowed):
        raise DecodeError(f"{name}: expected one of {allowed}, got {value!r:.40}")
    return value


def _bool(body, name):
    value = body.get(name)
    if not isinstance(value, bool):
        raise DecodeError(f"{name}: expected true or false, got {value!r:.40}")
    return value


def _ids(body, name):
    value = body.get(name)
    if not isinstance(value, list) or len(value) > MAX_ROWS:
        raise DecodeError(f"{name}: expected a list of ids")
    for i in value:
        if not isinstance(i, int) or isinstance(i, bool) or i < 0:
            raise DecodeError(f"{name}: expected non-negative integer ids, got {i!r:.40}")
    if len(set(value)) != len(value):
        raise DecodeError(f"{name}: duplicate ids")
    return tuple(value)


def _array(body, name, shape):
    """shape: a tuple whose first entry may be None (any number of rows)."""
    raw = body.get(name)
    if not isinstance(raw, bytes) or len(raw) % 8:
        raise DecodeError(f"{name}: expected float64 bytes")
    size = len(raw) // 8
    tail = math.prod(shape[1:])  # of a tuple: 1 us, np.prod 20-30 us
    rows = shape[0]
    if rows is None:
        if size % tail or size // tail > MAX_ROWS:
            raise DecodeError(f"{name}: {size} values do not fit rows of {shape[1:]}")
        rows = size // tail
    if size != rows * tail:
        raise DecodeError(f"{name}: expected shape {(rows, *shape[1:])}, got {size} values")
    if size <= SMALL_ARRAY:  # a round's or a command's few values: 2.7 us against numpy's 6.5
        values = struct.unpack(f"<{size}d", raw)
        if not all(map(math.isfinite, values)):
            raise DecodeError(f"{name}: non-finite values")
        arr = np.array(values, dtype=np.float64)
    else:
        arr = np.frombuffer(raw, dtype="<f8")
        if not np.isfinite(arr).all():
            raise DecodeError(f"{name}: non-finite values")
        arr = arr.copy()  # writable
    return arr.reshape((rows, *shape[1:])) if len(shape) > 1 else arr


SMALL_ARRAY = 32  # values; measured break-even of the two paths near 40


# Per-type decoders --------------------------------------------------------------------


def _sense(b):
    ids = _ids(b, "neighbor_ids")
    return Sensing(
        step=_int(b, "step"),
        sat=_int(b, "sat"),
        own=_array(b, "own", (6,)),
        neighbor_ids=ids,
        neighbor_states=_array(b, "neighbor_states", (len(ids), 6)),
        links=_links(b, len(ids)),
        link_schedule=_schedule(_present(b, "link_schedule")),
        own_eci_m=None if _present(b, "own_eci_m") is None else _array(b, "own_eci_m", (6,)),
    )


def _present(body, name):
    """A field that must be there, nil or not."""
    if name not in body:
        raise DecodeError(f"{name}: missing")
    return body[name]


def _schedule(value) -> LinkSchedule | None:
    """A sensing's link schedule: nil, or [cuts, partitions, windows] (messages/links.py)."""
    if value is None:
        return None
    if not isinstance(value, list) or len(value) != 3:
        raise DecodeError("link_schedule: expected [cuts, partitions, windows]")
    cuts, parts, windows = (_rows(value[i], name) for i, name in enumerate(_SCHEDULE_PARTS))
    bad = [r for r in cuts if len(r) != 4 or not all(_whole(v) for v in r)]
    bad += [r for r in parts if len(r) < 3 or not all(_whole(v) for v in r)]
    bad += [r for r in windows if len(r) != 5 or not all(_finite(v) for v in r)]
    if bad:
        raise DecodeError(f"link_schedule: bad row {bad[0]!r:.60}")
    return LinkSchedule(
        tuple(tuple(r) for r in cuts),
        tuple(tuple(r) for r in parts),
        tuple((float(a), float(b), float(c), float(d), float(e)) for a, b, c, d, e in windows),
    )


_SCHEDULE_PARTS = ("cuts", "partitions", "windows")


def _rows(value, name: str) -> list:
    if not isinstance(value, list) or len(value) > MAX_ROWS:
        raise DecodeError(f"link_schedule: {name}: expected a list of rows")
    if not all(isinstance(r, list) and len(r) <= MAX_ROWS for r in value):
        raise DecodeError(f"link_schedule: {name}: expected a list of rows")
    return value


def _whole(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0


def _finite(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _links(b, count: int) -> np.ndarray:
    """The sensing's link rows: none (ideal links) or one per neighbor."""
    if b.get("links") == b"":  # ideal links: the common case, without a numpy check
        return np.empty((0, LINK_COLUMNS))
    rows = _array(b, "links", (None, LINK_COLUMNS))
    if len(rows) not in (0, count):
        raise DecodeError(f"links: expected 0 or {count} rows, got {len(rows)}")
    states, delays, loss, planned = rows.T
    whole = (delays >= 0) & (delays == delays // 1)
    state_ok = (states == 0) | (states == 1) | (states == 2)
    if not (state_ok & whole & (loss >= 0) & (loss <= 1) & ((planned == 0) | (planned == 1))).all():
        raise DecodeError(
            "links: expected rows [state 0..2, whole steps >= 0, loss in 0..1, planned 0 or 1]"
        )
    return rows


def _plan(b):
    return NeighborPlan(
        step=_int(b, "step"), sender=_int(b, "sender"), states=_array(b, "states", (None, 6))
    )


def _round(b):
    ids = _ids(b, "copy_ids")
    return CoopRound(
        step=_int(b, "step"),
        sender=_int(b, "sender"),
        round=_int(b, "round", lower=1),
        terminal_rad=_float(b, "terminal_rad"),
        copy_ids=ids,
        copies_rad=_array(b, "copies_rad", (len(ids),)),
        edge_z_rad=_array(b, "edge_z_rad", (len(ids),)),
        edge_dual=_array(b, "edge_dual", (len(ids),)),
        settled=_bool(b, "settled"),
        final=_bool(b, "final"),
    )


def _values(b):
    return PluginRound(
        step=_int(b, "step"),
        sender=_int(b, "sender"),
        round=_int(b, "round", lower=1),
        values=_array(b, "values", (None,)),
        final=_bool(b, "final"),
    )


def _cmd(b):
    return Command(
        step=_int(b, "step"),
        sat=_int(b, "sat"),
        accel_rtn_m_s2=_array(b, "accel_rtn_m_s2", (3,)),
        setpoint_theta_rad=_float(b, "setpoint_theta_rad"),
        solve_s=_float(b, "solve_s"),
        qp_path=_str(b, "qp_path", QP_PATHS),
        plans_missing=_int(b, "plans_missing"),
        rounds=_int(b, "rounds"),
        residual_rad=_float(b, "residual_rad"),
    )


def _truth(b):
    ids, applied = _ids(b, "ids"), _ids(b, "applied_ids")
    return Truth(
        step=_int(b, "step"),
        t_s=_float(b, "t_s"),
        ids=ids,
        eci_m=_array(b, "eci_m", (len(ids), 6)),
        cyl=_array(b, "cyl", (len(ids), 6)),
        applied_ids=applied,
        applied_accel_rtn_m_s2=_array(b, "applied_accel_rtn_m_s2", (len(applied), 3)),
        applied_setpoint_theta_rad=_array(b, "applied_setpoint_theta_rad", (len(applied),)),
        applied_solve_s=_float(b, "applied_solve_s"),
        applied_fallbacks=_int(b, "applied_fallbacks"),
        links=_pairs(b, set(ids)),
    )


def _pairs(b, ids: set) -> np.ndarray:
    """The truth's link rows [a, b, state, loss, planned]: pairs a < b of the ring."""
    if b.get("links") == b"":  # ideal links
        return np.empty((0, 5))
    rows = _array(b, "links", (None, 5))
    first, second, states, loss, planned = rows.T
    ok = (first < second) & ((states == 0) | (states == 1) | (states == 2))
    ok &= (loss >= 0) & (loss <= 1) & ((planned == 0) | (planned == 1))
    ok &= np.isin(first, list(ids)) & np.isin(second, list(ids))
    if not ok.all():
        raise DecodeError("links: expected rows [a < b of the ring, state 0..2, loss, planned]")
    return rows


def _control(b):
    reason = b.get("reason", "")
    if not isinstance(reason, str):
        raise DecodeError("reason: expected a string")
    sats = _ids(b, "sats") if "sats" in b else ()
    injection = _present(b, "injection")
    if injection is not None and not isinstance(injection, dict):
        raise DecodeError("injection: expected a map")
    return RunControl(
        step=_int(b, "step"),
        action=ControlAction(_str(b, "action", CONTROL_ACTIONS)),
        reason=reason,
        sats=sats,
        injection=None if injection is None else _inject(injection),
    )


def _inject(b):
    return Injection(
        step=_int(b, "step", lower=NOW),
        action=InjectAction(_str(b, "action", tuple(InjectAction))),
        sats=_ids(b, "sats"),
        drop=_float(b, "drop"),
        burst_steps=_float(b, "burst_steps"),
        burst_loss=_float(b, "burst_loss"),
    )


def _inject_reply(b):
    text = b.get("text")
    if not isinstance(text, str) or len(text) > 1000:
        raise DecodeError("text: expected a line")
    return InjectReply(step=_int(b, "step"), accepted=_bool(b, "accepted"), text=text)


def _stats(b):
    counters = b.get("counters")
    if not isinstance(counters, dict):
        raise DecodeError("counters: expected a map")
    return NodeStats(
        step=_int(b, "step"),
        role=_str(b, "role", NODE_ROLES),
        node=_int(b, "node", lower=-1),
        counters=counters,
    )


_DECODERS = {
    MessageKind.SENSE: _sense,
    MessageKind.PLAN: _plan,
    MessageKind.ROUND: _round,
    MessageKind.PLUGIN_ROUND: _values,
    MessageKind.CMD: _cmd,
    MessageKind.TRUTH: _truth,
    MessageKind.CONTROL: _control,
    MessageKind.STATS: _stats,
    MessageKind.INJECT: _inject,
    MessageKind.INJECT_REPLY: _inject_reply,
}
assert set(_DECODERS) == set(MESSAGE_TYPES)


def decode(payload: bytes, expect: type | None = None):
    """bytes -> message, or DecodeError. ``expect`` restricts the type."""
    try:
        body = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several unrelated types on garbage
        raise DecodeError(f"not msgpack: {type(exc).__name__}") from None
    if not isinstance(body, dict):
        raise DecodeError("not a message map")
    version = body.get("v")
    if type(version) is not int or version != SCHEMA_VERSION:
        raise DecodeError(f"schema version {version!r:.20}, expected {SCHEMA_VERSION}")
    tag = body.get("t")
    if not isinstance(tag, str) or tag not in _DECODERS:
        raise DecodeError(f"unknown message type {tag!r:.20}")
    kind = cast(MessageKind, tag)  # a kind's value: equal to the kind, and hashed alike
    if expect is not None and MESSAGE_TYPES[kind] is not expect:
        raise DecodeError(f"expected {TYPE_TAGS[expect]}, got {tag}")
    return _DECODERS[kind](body)


__all__ = [
    "Command",
    "CoopRound",
    "DecodeError",
    "InjectReply",
    "Injection",
    "NeighborPlan",
    "NodeStats",
    "RunControl",
    "Sensing",
    "Truth",
    "PluginRound",
    "decode",
    "encode",
]
