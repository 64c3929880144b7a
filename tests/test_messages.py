"""The messages package: bit-exact round trips, hostile payloads, fuzzing, and the key space.

decode() is the trust boundary of every node: whatever arrives on the wire, it returns a valid
message or raises DecodeError, never anything else.
"""

from __future__ import annotations

import dataclasses
import inspect
import re
import struct
import sys

import msgpack
import numpy as np
import pytest
import zenoh
from hypothesis import example, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from ringmpc.messages import keys
from ringmpc.messages.codec import MAX_ROWS, SMALL_ARRAY, DecodeError, decode, encode
from ringmpc.messages.links import LinkSchedule
from ringmpc.messages.names import NODE_ROLES, QP_PATHS, ControlAction, InjectAction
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

FAST = settings(max_examples=150, deadline=None)
KNOWN_TYPES = tuple(MESSAGE_TYPES.values())

# Strategies ---------------------------------------------------------------------------------

EXTREME_FLOATS = (
    0.0,
    -0.0,
    1e300,
    -1e300,
    sys.float_info.max,
    -sys.float_info.max,
    sys.float_info.min,  # smallest normal
    5e-324,  # smallest subnormal
    -5e-324,
    np.pi,
)
finite_floats = st.one_of(
    st.sampled_from(EXTREME_FLOATS),
    st.floats(allow_nan=False, allow_infinity=False, width=64),
)
UINT64_MAX = 2**64 - 1
steps = st.integers(0, UINT64_MAX)  # msgpack carries any non-negative integer up to uint64
sat_ids = st.integers(0, UINT64_MAX)
id_lists = st.lists(st.integers(0, UINT64_MAX), unique=True, max_size=12).map(tuple)


def float_arrays(shape) -> st.SearchStrategy[np.ndarray]:
    return hnp.arrays(np.float64, shape, elements=finite_floats)


@st.composite
def sensings(draw) -> Sensing:
    ids = draw(id_lists)
    return Sensing(
        step=draw(steps),
        sat=draw(sat_ids),
        own=draw(float_arrays((6,))),
        neighbor_ids=ids,
        neighbor_states=draw(float_arrays((len(ids), 6))),
        links=draw(link_rows(len(ids))),
        link_schedule=draw(st.none() | link_schedules()),
        own_eci_m=draw(st.none() | float_arrays((6,))),
    )


@st.composite
def link_schedules(draw) -> LinkSchedule:
    """Cuts, partitions and drop windows as the plant announces them after an injection."""
    whole = st.integers(0, 100_000)
    cuts = draw(st.lists(st.tuples(whole, whole, whole, whole), max_size=4))
    parts = draw(st.lists(st.lists(whole, min_size=3, max_size=6).map(tuple), max_size=3))
    window = st.tuples(whole.map(float), whole.map(float), finite_floats, finite_floats,
                       finite_floats)  # fmt: skip
    return LinkSchedule(tuple(cuts), tuple(parts), tuple(draw(st.lists(window, max_size=3))))


@st.composite
def injections(draw) -> Injection:
    return Injection(
        step=draw(st.integers(NOW, 2**40)),
        action=draw(st.sampled_from(tuple(InjectAction))),
        sats=tuple(draw(st.lists(st.integers(0, 10_000), unique=True, max_size=5))),
        drop=draw(finite_floats),
        burst_steps=draw(finite_floats),
        burst_loss=draw(finite_floats),
    )


@st.composite
def inject_replies(draw) -> InjectReply:
    text = draw(st.text(max_size=200))
    return InjectReply(step=draw(st.integers(0, 2**40)), accepted=draw(st.booleans()), text=text)


def link_rows(count: int):
    """None (ideal links) or one valid row [state, delay steps, loss, planned] per neighbor."""
    row = st.tuples(
        st.sampled_from([0.0, 1.0, 2.0]),
        st.integers(0, 1000).map(float),
        st.floats(0.0, 1.0, allow_nan=False),
        st.sampled_from([0.0, 1.0]),
    )
    rows = st.lists(row, min_size=count, max_size=count).map(
        lambda r: np.array(r, dtype=float).reshape(-1, 4)
    )
    return st.one_of(st.just(np.zeros((0, 4))), rows)


@st.composite
def plans(draw) -> NeighborPlan:
    np_rows = draw(st.integers(0, 40))
    return NeighborPlan(
        step=draw(steps), sender=draw(sat_ids), states=draw(float_arrays((np_rows, 6)))
    )


@st.composite
def coop_rounds(draw) -> CoopRound:
    ids = draw(id_lists)
    return CoopRound(
        step=draw(steps),
        sender=draw(sat_ids),
        round=draw(st.integers(1, UINT64_MAX)),
        terminal_rad=draw(finite_floats),
        copy_ids=ids,
        copies_rad=draw(float_arrays((len(ids),))),
        edge_z_rad=draw(float_arrays((len(ids),))),
        edge_dual=draw(float_arrays((len(ids),))),
        settled=draw(st.booleans()),
        final=draw(st.booleans()),
    )


@st.composite
def plugin_rounds(draw) -> PluginRound:
    return PluginRound(
        step=draw(steps),
        sender=draw(sat_ids),
        round=draw(st.integers(1, UINT64_MAX)),
        values=draw(float_arrays((draw(st.integers(0, 40)),))),
        final=draw(st.booleans()),
    )


@st.composite
def commands(draw) -> Command:
    return Command(
        step=draw(steps),
        sat=draw(sat_ids),
        accel_rtn_m_s2=draw(float_arrays((3,))),
        setpoint_theta_rad=draw(finite_floats),
        solve_s=draw(finite_floats),
        qp_path=draw(st.sampled_from([str(p) for p in QP_PATHS])),
        plans_missing=draw(st.integers(0, UINT64_MAX)),
        rounds=draw(st.integers(0, UINT64_MAX)),
        residual_rad=draw(finite_floats),
    )


@st.composite
def truths(draw) -> Truth:
    ids, applied = draw(id_lists), draw(id_lists)
    return Truth(
        step=draw(steps),
        t_s=draw(finite_floats),
        ids=ids,
        eci_m=draw(float_arrays((len(ids), 6))),
        cyl=draw(float_arrays((len(ids), 6))),
        applied_ids=applied,
        applied_accel_rtn_m_s2=draw(float_arrays((len(applied), 3))),
        applied_setpoint_theta_rad=draw(float_arrays((len(applied),))),
        applied_solve_s=draw(finite_floats),
        applied_fallbacks=draw(st.integers(0, 1000)),
    )


@st.composite
def run_controls(draw) -> RunControl:
    return RunControl(
        step=draw(steps),
        action=draw(st.sampled_from(CONTROL_ACTIONS)),
        reason=draw(st.text()),
        sats=tuple(draw(st.lists(st.integers(0, 10_000), unique=True, max_size=5))),
        injection=draw(st.none() | injections()),
    )


counter_values = st.one_of(
    st.integers(-(2**63), UINT64_MAX), finite_floats, st.text(max_size=8), st.booleans()
)


@st.composite
def node_stats(draw) -> NodeStats:
    return NodeStats(
        step=draw(steps),
        role=draw(st.sampled_from([str(r) for r in NODE_ROLES])),
        node=draw(st.integers(-1, UINT64_MAX)),
        counters=draw(st.dictionaries(st.text(max_size=12), counter_values, max_size=6)),
    )


ROUND_TRIP_STRATEGIES = {
    Sensing: sensings(),
    NeighborPlan: plans(),
    CoopRound: coop_rounds(),
    PluginRound: plugin_rounds(),
    Command: commands(),
    Truth: truths(),
    RunControl: run_controls(),
    NodeStats: node_stats(),
    Injection: injections(),
    InjectReply: inject_replies(),
}

# One valid message of each type, the starting point of every hostile mutation.
VALID = {
    Sensing: Sensing(
        step=12,
        sat=3,
        own=np.array([100.0, 0.5, -20.0, 0.01, 1e-3, 0.0]),
        neighbor_ids=(2, 4, 5),
        neighbor_states=np.arange(18.0).reshape(3, 6) + 0.5,
        links=np.array([[0.0, 0.0, 0.0, 1.0], [1.0, 2.0, 0.25, 1.0], [2.0, 0.0, 1.0, 0.0]]),
        own_eci_m=np.array([6.9e6, 1.0e3, -2.0e3, -1.0, 4.5e3, 6.0e3]),
    ),
    NeighborPlan: NeighborPlan(step=12, sender=3, states=np.linspace(-1, 1, 30).reshape(5, 6)),
    CoopRound: CoopRound(
        step=12,
        sender=3,
        round=2,
        terminal_rad=-0.01,
        copy_ids=(2, 4),
        copies_rad=np.array([0.02, -0.03]),
        edge_z_rad=np.array([0.015, -0.025]),
        edge_dual=np.array([1e-4, -2e-4]),
        settled=False,
        final=True,
    ),
    PluginRound: PluginRound(
        step=12, sender=3, round=2, values=np.array([0.5, -1e-3]), final=False
    ),
    Command: Command(
        step=12,
        sat=3,
        accel_rtn_m_s2=np.array([1e-3, -2e-4, 0.0]),
        setpoint_theta_rad=1.25,
        solve_s=2.5e-3,
        qp_path="clarabel",
        plans_missing=1,
        rounds=4,
        residual_rad=3e-5,
    ),
    Truth: Truth(
        step=12,
        t_s=120.0,
        ids=(0, 1, 2),
        eci_m=np.arange(18.0).reshape(3, 6) * 1e6,
        cyl=np.arange(18.0).reshape(3, 6) - 9.0,
        applied_ids=(0, 2),
        applied_accel_rtn_m_s2=np.array([[1e-4, -2e-4, 0.0], [0.0, 3e-4, 0.0]]),
        applied_setpoint_theta_rad=np.array([0.5, 2.1]),
        applied_solve_s=0.004,
        applied_fallbacks=1,
        links=np.array([[0.0, 1.0, 0.0, 0.1, 1.0], [1.0, 2.0, 2.0, 0.0, 0.0]]),
    ),
    RunControl: RunControl(step=12, action=ControlAction.STOP, reason="all satellites on station"),
    NodeStats: NodeStats(step=12, role="agent", node=3, counters={"sent": 10, "plans_missing": 2}),
    Injection: Injection(step=NOW, action=InjectAction.CUT, sats=(3, 4)),
    InjectReply: InjectReply(step=40, accepted=True, text="accepted: cut 3 -> 4 from step 40"),
}
TYPES = pytest.mark.parametrize("cls", KNOWN_TYPES, ids=lambda cls: cls.__name__)


def array_fields(cls) -> list[str]:
    return [
        f.name
        for f in dataclasses.fields(cls)
        if isinstance(getattr(VALID[cls], f.name), np.ndarray)
    ]


ARRAY_FIELDS = [
    pytest.param(cls, name, id=f"{cls.__name__}.{name}")
    for cls in KNOWN_TYPES
    for name in array_fields(cls)
]

# Helpers ------------------------------------------------------------------------------------

MISSING = object()


def pack(obj) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def body_of(message) -> dict:
    return msgpack.unpackb(encode(message), raw=False)


def mutated(message, **changes) -> bytes:
    """The valid encoded body of ``message`` with some fields replaced (or removed: MISSING)."""
    body = body_of(message)
    for name, value in changes.items():
        if value is MISSING:
            del body[name]
        else:
            body[name] = value
    return pack(body)


def with_array_value(cls, name, index, value) -> bytes:
    arr = np.frombuffer(body_of(VALID[cls])[name], dtype="<f8").copy()
    arr[index] = value
    return mutated(VALID[cls], **{name: arr.tobytes()})


def assert_rejected(payload, expect=None) -> None:
    with pytest.raises(DecodeError):
        decode(payload, expect=expect)


def float_bits(x: float) -> bytes:
    return struct.pack("<d", x)


def assert_same_value(got, want, where: str) -> None:
    """Bit-exact equality, types included (so -0.0 != 0.0, True != 1, list != tuple)."""
    if isinstance(want, np.ndarray):
        assert isinstance(got, np.ndarray), where
        assert got.dtype == np.float64, where
        assert got.shape == want.shape, where
        assert np.array_equal(got, want), where
        assert got.tobytes() == np.ascontiguousarray(want, dtype=np.float64).tobytes(), where
        return
    assert type(got) is type(want), f"{where}: {type(got).__name__} != {type(want).__name__}"
    if isinstance(want, float):
        assert float_bits(got) == float_bits(want), f"{where}: {got!r} != {want!r}"
    elif isinstance(want, dict):
        assert got.keys() == want.keys(), where
        for k in want:
            assert_same_value(got[k], want[k], f"{where}[{k!r}]")
    elif isinstance(want, (tuple, list)):
        assert len(got) == len(want), where
        for i, (g, w) in enumerate(zip(got, want, strict=True)):
            assert_same_value(g, w, f"{where}[{i}]")
    else:
        assert got == want, where


def assert_same_message(got, want) -> None:
    assert type(got) is type(want)
    for f in dataclasses.fields(want):
        assert_same_value(getattr(got, f.name), getattr(want, f.name), f.name)


# 1. Round trips -----------------------------------------------------------------------------


def test_every_registered_message_type_has_a_round_trip_strategy():
    assert set(ROUND_TRIP_STRATEGIES) == set(MESSAGE_TYPES.values())
    assert set(VALID) == set(MESSAGE_TYPES.values())


@TYPES
@FAST
@given(data=st.data())
def test_every_message_type_survives_encode_and_decode_bit_exact(cls, data):
    message = data.draw(ROUND_TRIP_STRATEGIES[cls])
    payload = encode(message)
    assert isinstance(payload, bytes)
    assert_same_message(decode(payload), message)
    assert_same_message(decode(payload, expect=cls), message)


@TYPES
def test_every_valid_sample_message_survives_encode_and_decode(cls):
    assert_same_message(decode(encode(VALID[cls])), VALID[cls])


@pytest.mark.parametrize("x", EXTREME_FLOATS, ids=repr)
def test_extreme_finite_floats_survive_in_every_float_field_and_array(x):
    messages = [
        Command(
            step=UINT64_MAX,
            sat=UINT64_MAX,
            accel_rtn_m_s2=np.full(3, x),
            setpoint_theta_rad=x,
            solve_s=x,
            qp_path="fallback",
            plans_missing=UINT64_MAX,
        ),
        Truth(step=0, t_s=x, ids=(0, UINT64_MAX), eci_m=np.full((2, 6), x), cyl=np.full((2, 6), x)),
        Sensing(
            step=0,
            sat=0,
            own=np.full(6, x),
            neighbor_ids=(1,),
            neighbor_states=np.full((1, 6), x),
        ),
        NeighborPlan(step=0, sender=0, states=np.full((7, 6), x)),
        NodeStats(step=0, role="central", node=-1, counters={"x": x}),
    ]
    for message in messages:
        assert_same_message(decode(encode(message)), message)


def test_a_plan_with_no_rows_and_a_sensing_with_no_neighbors_survive_the_round_trip():
    plan = NeighborPlan(step=1, sender=2, states=np.zeros((0, 6)))
    alone = Sensing(
        step=1, sat=2, own=np.zeros(6), neighbor_ids=(), neighbor_states=np.zeros((0, 6))
    )
    assert_same_message(decode(encode(plan)), plan)
    assert_same_message(decode(encode(alone)), alone)


def test_decoded_arrays_have_the_shapes_the_schema_implies():
    sensing = decode(encode(VALID[Sensing]))
    assert sensing.own.shape == (6,)
    assert sensing.neighbor_states.shape == (3, 6)
    assert sensing.links.shape == (3, 4)
    assert sensing.own_eci_m.shape == (6,)
    assert decode(encode(VALID[NeighborPlan])).states.shape == (5, 6)
    assert decode(encode(VALID[Command])).accel_rtn_m_s2.shape == (3,)
    truth = decode(encode(VALID[Truth]))
    assert truth.eci_m.shape == truth.cyl.shape == (3, 6)


# 2. expect ----------------------------------------------------------------------------------


def test_decode_expecting_a_command_rejects_a_valid_sensing():
    with pytest.raises(DecodeError):
        decode(encode(VALID[Sensing]), expect=Command)


@pytest.mark.parametrize(
    ("cls", "other"),
    [(a, b) for a in KNOWN_TYPES for b in KNOWN_TYPES if a is not b],
    ids=lambda cls: cls.__name__,
)
def test_decode_expecting_one_type_rejects_every_other_type(cls, other):
    assert_rejected(encode(VALID[cls]), expect=other)


# 3. Hostile inputs --------------------------------------------------------------------------


@FAST
@given(payload=st.binary(max_size=512))
def test_random_bytes_are_rejected_with_a_decode_error(payload):
    assert_rejected(payload)


def test_decode_error_is_a_value_error():
    assert issubclass(DecodeError, ValueError)


@pytest.mark.parametrize("payload", [None, "not bytes", 42, 1.5, [b"\x80"]], ids=repr)
def test_a_payload_that_is_not_bytes_is_rejected(payload):
    assert_rejected(payload)


@TYPES
def test_every_proper_prefix_of_a_valid_payload_is_rejected(cls):
    payload = encode(VALID[cls])
    for n in range(len(payload)):
        assert_rejected(payload[:n])


@TYPES
def test_trailing_bytes_after_a_valid_payload_are_rejected(cls):
    assert_rejected(encode(VALID[cls]) + b"\x00")
    assert_rejected(encode(VALID[cls]) * 2)


@TYPES
@pytest.mark.parametrize(
    "version", [0, 1, 2, -1, SCHEMA_VERSION + 1, "1", b"\x01", None, 1.5, [1]], ids=repr
)
def test_a_wrong_schema_version_is_rejected(cls, version):
    assert_rejected(mutated(VALID[cls], v=version))


@TYPES
def test_a_payload_without_a_schema_version_is_rejected(cls):
    assert_rejected(mutated(VALID[cls], v=MISSING))


@TYPES
def test_a_payload_without_a_type_tag_is_rejected(cls):
    assert_rejected(mutated(VALID[cls], t=MISSING))


@pytest.mark.parametrize(
    "tag",
    ["nope", "", "Sense", "SENSE", "sense ", b"sense", None, 0, 1.0, True, [], ["sense"], {}],
    ids=repr,
)
def test_an_unknown_or_malformed_type_tag_is_rejected(tag):
    assert_rejected(mutated(VALID[Sensing], t=tag))


def test_a_valid_body_under_another_types_tag_is_rejected():
    for cls in KNOWN_TYPES:
        for tag in MESSAGE_TYPES:
            if MESSAGE_TYPES[tag] is not cls:
                assert_rejected(mutated(VALID[cls], t=tag))


OPTIONAL_ON_THE_WIRE = {(RunControl, "reason"), (RunControl, "sats")}


@pytest.mark.parametrize(
    ("cls", "name"),
    [
        pytest.param(cls, f.name, id=f"{cls.__name__}.{f.name}")
        for cls in KNOWN_TYPES
        for f in dataclasses.fields(cls)
        if (cls, f.name) not in OPTIONAL_ON_THE_WIRE
    ],
)
def test_a_payload_missing_a_required_field_is_rejected(cls, name):
    assert_rejected(mutated(VALID[cls], **{name: MISSING}))


def test_a_control_message_without_a_reason_decodes_with_an_empty_reason():
    message = decode(mutated(VALID[RunControl], reason=MISSING))
    assert message == RunControl(step=12, action="stop", reason="")


BAD_COUNTS = ["3", b"3", True, False, 3.0, 3.5, -1, None, [3], {"n": 3}]
BAD_FLOATS = ["1.0", b"1.0", True, False, None, [1.0], float("nan"), float("inf"), -float("inf")]
WRONG_FIELD_VALUES = (
    [(cls, "step", v) for cls in KNOWN_TYPES if cls is not Injection for v in BAD_COUNTS]
    # an injection's step may be NOW (-1: the next step boundary), never below
    + [(Injection, "step", v) for v in BAD_COUNTS if v != NOW]
    + [(Injection, "step", -2)]
    + [(Injection, "action", v) for v in ["cut ", "CUT", "", 1, None, b"cut"]]
    + [(Injection, "drop", v) for v in BAD_FLOATS]
    + [(InjectReply, "accepted", v) for v in [1, 0, None, "true"]]
    + [(InjectReply, "text", v) for v in [None, 1, b"ok", "x" * 1001]]
    + [(Sensing, "sat", v) for v in BAD_COUNTS]
    + [(NeighborPlan, "sender", v) for v in BAD_COUNTS]
    + [(Command, "sat", v) for v in BAD_COUNTS]
    + [(Command, "plans_missing", v) for v in BAD_COUNTS]
    + [(Command, "setpoint_theta_rad", v) for v in BAD_FLOATS]
    + [(Command, "solve_s", v) for v in BAD_FLOATS]
    + [(Truth, "t_s", v) for v in BAD_FLOATS]
    + [
        (Command, "qp_path", v)
        for v in [1, None, True, b"clarabel", "Clarabel", "dense", "", ["clarabel"]]
    ]
    + [(RunControl, "action", v) for v in ["start", "STOP", "", 1, None, b"stop", ["stop"]]]
    + [(RunControl, "reason", v) for v in [1, None, b"done", ["done"], {"why": "done"}]]
    + [(NodeStats, "role", v) for v in ["observer", "Agent", "", 1, None, b"agent"]]
    + [(NodeStats, "node", v) for v in [-2, "3", b"3", True, 1.5, None, [3]]]
    + [(NodeStats, "counters", v) for v in [[], ["sent", 1], None, "sent", 3, b"\x80"]]
    + [
        (cls, name, v)
        for cls, name in [(Sensing, "neighbor_ids"), (Truth, "ids")]
        for v in [None, "012", b"\x00\x01\x02", 3, {"0": 1}]
    ]
)


@pytest.mark.parametrize(
    ("cls", "name", "value"),
    [
        pytest.param(cls, name, value, id=f"{cls.__name__}.{name}={value!r}")
        for cls, name, value in WRONG_FIELD_VALUES
    ],
)
def test_a_field_of_the_wrong_type_or_range_is_rejected(cls, name, value):
    assert_rejected(mutated(VALID[cls], **{name: value}))


@pytest.mark.parametrize(
    "ids",
    [[2, -1], [2, True], [2, 4.0], [2, "4"], [2, None], [2, [4]]],
    ids=repr,
)
def test_malformed_neighbor_ids_are_rejected(ids):
    assert_rejected(mutated(VALID[Sensing], neighbor_ids=ids))


def test_duplicate_ids_are_rejected():
    assert_rejected(mutated(VALID[Sensing], neighbor_ids=[2, 2]))
    assert_rejected(mutated(VALID[Truth], ids=[0, 1, 1]))
    assert_rejected(mutated(VALID[Truth], ids=[7, 7, 7]))


NON_FINITE = [float("nan"), float("inf"), -float("inf")]
SIGNALLING_NAN = np.frombuffer(bytes.fromhex("010000000000f07f"), dtype="<f8")[0]


@pytest.mark.parametrize(("cls", "name"), ARRAY_FIELDS)
@pytest.mark.parametrize("bad", [*NON_FINITE, SIGNALLING_NAN], ids=["nan", "inf", "-inf", "snan"])
@pytest.mark.parametrize("index", [0, -1], ids=["first", "last"])
def test_non_finite_values_inside_arrays_are_rejected(cls, name, bad, index):
    assert_rejected(with_array_value(cls, name, index, bad))


@pytest.mark.parametrize("rows", [1, 5, 6, 60], ids=lambda r: f"{6 * r}values")
@pytest.mark.parametrize(
    "bad", [None, *NON_FINITE, SIGNALLING_NAN], ids=["finite", "nan", "inf", "-inf", "snan"]
)
def test_small_and_large_arrays_decode_alike(rows, bad):
    """The decoder checks a few values in Python and many with numpy (codec.SMALL_ARRAY):
    both paths give the same exact, writable values and refuse the same non-finite ones."""
    assert 6 * 5 <= SMALL_ARRAY < 6 * 6  # 5 rows take the Python path, 6 numpy's
    states = np.random.default_rng(rows).normal(scale=1e7, size=(rows, 6))
    states[0, 0], states[-1, -1] = -sys.float_info.max, sys.float_info.min
    if bad is not None:
        states[rows // 2, 3] = bad
        assert_rejected(encode(NeighborPlan(step=1, sender=2, states=states)))
        return
    got = decode(encode(NeighborPlan(step=1, sender=2, states=states))).states
    assert got.dtype == np.float64 and got.flags.writeable and got.shape == (rows, 6)
    assert got.tobytes() == states.tobytes()


@pytest.mark.parametrize(("cls", "name"), ARRAY_FIELDS)
@pytest.mark.parametrize("delta", [-1, 1, -7, 7, 9], ids=lambda d: f"{d:+d}B")
def test_array_bytes_that_are_not_a_multiple_of_eight_are_rejected(cls, name, delta):
    raw = body_of(VALID[cls])[name]
    raw = raw[:delta] if delta < 0 else raw + b"\x00" * delta
    assert_rejected(mutated(VALID[cls], **{name: raw}))


@pytest.mark.parametrize(("cls", "name"), ARRAY_FIELDS)
@pytest.mark.parametrize("delta", [-1, 1, -6, 6], ids=lambda d: f"{d:+d}values")
def test_arrays_with_the_wrong_number_of_values_for_their_shape_are_rejected(cls, name, delta):
    raw = body_of(VALID[cls])[name]
    raw = raw[: 8 * delta] if delta < 0 else raw + np.zeros(delta).tobytes()
    payload = mutated(VALID[cls], **{name: raw})
    if cls is NeighborPlan and delta % 6 == 0:
        # a plan carries any number of whole rows: one row more or less is a valid plan
        assert decode(payload).states.shape == (5 + delta // 6, 6)
    elif cls is PluginRound:  # a plugin's round carries as many values as it likes
        assert decode(payload).values.shape == (max(2 + delta, 0),)
    else:
        assert_rejected(payload)


@pytest.mark.parametrize(("cls", "name"), ARRAY_FIELDS)
@pytest.mark.parametrize(
    "value",
    [None, 0.0, "\x00" * 48, [0.0] * 6, [[0.0] * 6] * 2, b""],
    ids=["None", "float", "str", "list", "nested-list", "empty-bytes"],
)
def test_arrays_sent_as_anything_but_their_float64_bytes_are_rejected(cls, name, value):
    payload = mutated(VALID[cls], **{name: value})
    if cls is NeighborPlan and value == b"":
        assert decode(payload).states.shape == (0, 6)  # a plan of no rows is a valid plan
    elif cls is PluginRound and value == b"":
        assert decode(payload).values.shape == (0,)  # and a round of no values
    elif cls is Sensing and name == "links" and value == b"":
        assert decode(payload).links.shape == (0, 4)  # ideal links: no rows
    elif cls is Truth and name == "links" and value == b"":
        assert decode(payload).links.shape == (0, 5)
    elif cls is Sensing and name == "own_eci_m" and value is None:
        assert decode(payload).own_eci_m is None  # nil: no fix (nothing modelled on board)
    else:
        assert_rejected(payload)


def test_neighbor_state_rows_must_match_the_neighbor_ids():
    sensing = VALID[Sensing]
    rows = sensing.neighbor_states
    assert_rejected(mutated(sensing, neighbor_ids=[2, 4, 6, 7]))
    assert_rejected(mutated(sensing, neighbor_ids=[2]))
    assert_rejected(mutated(sensing, neighbor_ids=[]))
    assert_rejected(mutated(sensing, neighbor_states=rows[:1].tobytes()))
    assert_rejected(mutated(sensing, neighbor_states=np.vstack([rows, rows]).tobytes()))
    assert_rejected(mutated(sensing, neighbor_states=rows.T.reshape(3, 6).tobytes()[:-16]))


def test_a_sensing_names_no_links_or_one_valid_row_per_neighbor():
    """Ideal links: no rows; geometric ones: [state 0..2, whole steps >= 0, loss in 0..1,
    planned 0 or 1]."""
    sensing = VALID[Sensing]
    assert decode(mutated(sensing, links=b"")).links.shape == (0, 4)
    assert decode(encode(sensing)).sensed().keys() == {2, 4}  # 5's link is out of sight
    good = sensing.links
    for row, bad in ((0, [3.0, 0.0, 0.0, 1.0]), (1, [1.0, -1.0, 0.0, 1.0]),
                     (1, [1.0, 0.5, 0.0, 1.0]), (2, [0.0, 0.0, 1.5, 0.0]),
                     (2, [0.0, 0.0, -0.1, 0.0]), (0, [0.0, 0.0, 0.0, 0.5])):  # fmt: skip
        rows = good.copy()
        rows[row] = bad
        assert_rejected(mutated(sensing, links=rows.tobytes()))
    assert_rejected(mutated(sensing, links=good[:2].tobytes()))


def test_a_truth_s_links_are_pairs_of_its_ring():
    truth = VALID[Truth]
    good = truth.links
    for row, bad in ((0, [1.0, 0.0, 0.0, 0.1, 1.0]), (0, [0.0, 7.0, 0.0, 0.1, 1.0]),
                     (1, [1.0, 2.0, 3.0, 0.0, 0.0]), (1, [1.0, 2.0, 2.0, 1.5, 0.0]),
                     (1, [1.0, 2.0, 2.0, 0.0, 0.5])):  # fmt: skip
        rows = good.copy()
        rows[row] = bad
        assert_rejected(mutated(truth, links=rows.tobytes()))


def test_truth_arrays_must_have_one_row_per_id():
    truth = VALID[Truth]
    assert_rejected(mutated(truth, ids=[0, 1]))
    assert_rejected(mutated(truth, ids=[0, 1, 2, 3]))
    assert_rejected(mutated(truth, eci_m=truth.eci_m[:2].tobytes()))
    assert_rejected(mutated(truth, cyl=np.vstack([truth.cyl, truth.cyl[:1]]).tobytes()))


@pytest.mark.parametrize(
    "value",
    [
        lambda body: list(body.values()),
        lambda body: list(body.items()),
        lambda body: [],
        lambda body: None,
        lambda body: 1,
        lambda body: "sense",
        lambda body: b"sense",
        lambda body: {},
        lambda body: {"v": SCHEMA_VERSION},
    ],
    ids=["values", "items", "empty-list", "nil", "int", "str", "bin", "empty-map", "only-v"],
)
def test_a_msgpack_value_that_is_not_a_message_map_is_rejected(value):
    assert_rejected(pack(value(body_of(VALID[Sensing]))))


def test_a_map_with_non_string_keys_is_rejected():
    body = body_of(VALID[Command])
    assert_rejected(pack({**body, 1: 2}))
    assert_rejected(pack({(k.encode() if k == "step" else k): v for k, v in body.items()}))


def map_header(n: int) -> bytes:
    return b"\xdf" + n.to_bytes(4, "big")


HUGE_HEADERS = {
    "map32": b"\xdf\xff\xff\xff\xff",
    "array32": b"\xdd\xff\xff\xff\xff",
    "bin32": b"\xc6\xff\xff\xff\xff",
    "str32": b"\xdb\xff\xff\xff\xff",
    "ext32": b"\xc9\xff\xff\xff\xff\x01",
}


@pytest.mark.parametrize("header", HUGE_HEADERS.values(), ids=HUGE_HEADERS.keys())
def test_huge_declared_sizes_are_rejected(header):
    assert_rejected(header)
    assert_rejected(header + b"\x00" * 64)


@pytest.mark.parametrize("header", HUGE_HEADERS.values(), ids=HUGE_HEADERS.keys())
def test_a_huge_declared_size_inside_a_valid_looking_message_is_rejected(header):
    fields = {"v": SCHEMA_VERSION, "t": "plan", "step": 0, "sender": 0}
    head = map_header(len(fields) + 1) + b"".join(pack(k) + pack(v) for k, v in fields.items())
    assert_rejected(head + pack("states") + header + b"\x00" * 48)
    assert_rejected(map_header(2**32 - 1) + head[5:])


def test_more_rows_or_ids_than_the_limit_are_rejected():
    too_many = MAX_ROWS + 1
    assert_rejected(mutated(VALID[NeighborPlan], states=np.zeros((too_many, 6)).tobytes()))
    assert_rejected(mutated(VALID[Truth], ids=list(range(too_many))))
    assert_rejected(mutated(VALID[Sensing], neighbor_ids=list(range(too_many))))


msgpack_values = st.recursive(
    st.one_of(
        st.none(),
        st.booleans(),
        st.integers(-(2**63), UINT64_MAX),
        st.floats(width=64),
        st.text(max_size=10),
        st.binary(max_size=64),
        st.sampled_from(list(MESSAGE_TYPES)),
    ),
    lambda children: st.one_of(
        st.lists(children, max_size=4), st.dictionaries(st.text(max_size=6), children, max_size=4)
    ),
    max_leaves=12,
)
FIELD_NAMES = sorted({f.name for cls in KNOWN_TYPES for f in dataclasses.fields(cls)})
hostile_bodies = st.fixed_dictionaries(
    {
        "v": st.one_of(st.just(SCHEMA_VERSION), msgpack_values),
        "t": st.one_of(st.sampled_from(list(MESSAGE_TYPES)), msgpack_values),
    },
    optional={name: msgpack_values for name in FIELD_NAMES},
)


@FAST
@given(body=hostile_bodies)
@example(body={"v": SCHEMA_VERSION, "t": []})
def test_arbitrary_msgpack_maps_decode_to_a_known_message_or_raise_decode_error(body):
    try:
        message = decode(pack(body))
    except DecodeError:
        return
    assert isinstance(message, KNOWN_TYPES)


# 4. Fuzzing ---------------------------------------------------------------------------------

MUTATIONS_PER_TYPE = 3000


def mutate(payload: bytes, rng: np.random.Generator) -> bytes:
    """One to three random byte edits: flip bits of a byte, insert a byte, delete a byte."""
    data = bytearray(payload)
    for _ in range(int(rng.integers(1, 4))):
        op = int(rng.integers(3))
        if op == 0 and data:
            data[int(rng.integers(len(data)))] ^= int(rng.integers(1, 256))
        elif op == 1:
            data.insert(int(rng.integers(len(data) + 1)), int(rng.integers(256)))
        elif data:
            del data[int(rng.integers(len(data)))]
    return bytes(data)


@TYPES
def test_random_byte_mutations_of_a_valid_payload_never_escape_as_another_exception(cls):
    rng = np.random.default_rng(20261213 + list(MESSAGE_TYPES).index(TYPE_TAGS[cls]))
    payload = encode(VALID[cls])
    escaped, accepted = [], 0
    for _ in range(MUTATIONS_PER_TYPE):
        candidate = mutate(payload, rng)
        try:
            message = decode(candidate)
        except DecodeError:
            continue
        except Exception as exc:  # counting exactly these is the point
            escaped.append(f"{type(exc).__name__}: {exc} <- {candidate.hex()}")
            continue
        accepted += 1
        assert isinstance(message, KNOWN_TYPES), candidate.hex()
        for f in dataclasses.fields(message):
            value = getattr(message, f.name)
            if isinstance(value, np.ndarray):
                assert value.dtype == np.float64 and np.all(np.isfinite(value)), candidate.hex()
    assert not escaped, f"{len(escaped)}/{MUTATIONS_PER_TYPE} escaped: " + "\n".join(escaped[:5])
    assert accepted < MUTATIONS_PER_TYPE  # the mutations do reach the validation


# 5. Keys ------------------------------------------------------------------------------------

KEY_CASES = [
    ("sense", ("r1", 7), "ringmpc/r1/sat/7/sense"),
    ("sense_all", ("r1",), "ringmpc/r1/sat/*/sense"),
    ("plan", ("r1", 7, [9, 8, 9]), "ringmpc/r1/sat/7/plan/8/9"),
    ("plans_to", ("r1", 8), "ringmpc/r1/sat/*/plan/**/8/**"),
    ("plans_from", ("r1", 7), "ringmpc/r1/sat/7/plan/**"),
    ("plans_every", ("r1",), "ringmpc/r1/sat/*/plan/**"),
    ("coop_round", ("r1", 7, [9, 8]), "ringmpc/r1/sat/7/round/8/9"),
    ("coop_rounds_to", ("r1", 8), "ringmpc/r1/sat/*/round/**/8/**"),
    ("coop_rounds_from", ("r1", 7), "ringmpc/r1/sat/7/round/**"),
    ("plugin_round", ("r1", 7, [9, 8]), "ringmpc/r1/sat/7/plugin-round/8/9"),
    ("plugin_rounds_to", ("r1", 8), "ringmpc/r1/sat/*/plugin-round/**/8/**"),
    ("plugin_rounds_from", ("r1", 7), "ringmpc/r1/sat/7/plugin-round/**"),
    ("command", ("r1", 7), "ringmpc/r1/sat/7/cmd"),
    ("command_all", ("r1",), "ringmpc/r1/sat/*/cmd"),
    ("truth", ("r1",), "ringmpc/r1/truth"),
    ("control", ("r1",), "ringmpc/r1/control"),
    ("stats", ("r1", "agent", 7), "ringmpc/r1/stats/agent/7"),
    ("stats_all", ("r1",), "ringmpc/r1/stats/**"),
    ("alive", ("r1", "central", -1), "ringmpc/r1/alive/central/-1"),
    ("alive_all", ("r1", "plant"), "ringmpc/r1/alive/plant/*/*"),
    ("token_node", ("ringmpc/r1/alive/agent/3/i9f",), "ringmpc/r1/alive/agent/3"),
    ("token_answers_from", ("ringmpc/r1/alive/agent/3/i9f-from5",), 5),
    ("claim", ("r1",), "ringmpc/r1/claim"),
    ("inject", ("r1",), "ringmpc/r1/inject"),
    ("hold", ("r1",), "ringmpc/r1/hold"),
]
KEY_HELPERS = {"check_run", "sat_of", "last_int", "node_role"}
CONCRETE_BUILDERS = (
    "sense",
    "plan",
    "coop_round",
    "plugin_round",
    "command",
    "truth",
    "control",
    "stats",
    "alive",
    "claim",
    "inject",
    "hold",
)


def documented_key_patterns() -> list[re.Pattern]:
    """The docstring's key lines, with every <placeholder> standing for one chunk and a
    trailing ``/...`` for any more of the one before."""
    lines = [ln.split()[0] for ln in keys.__doc__.splitlines() if ln.strip().startswith("ringmpc/")]

    def chunk(part: str) -> str:
        if part == "/...":
            return "(/[^/*]+)*"
        return "[^/*]+" if part.startswith("<") else re.escape(part)

    return [
        re.compile("".join(chunk(part) for part in re.split(r"(<[a-z]+>|/\.\.\.)", line)) + "$")
        for line in lines
    ]


def test_a_token_nodes_role_and_id_are_read_back():
    node = keys.token_node(keys.alive("r1", "central", 0) + "/i9f")
    assert (keys.node_role(node), keys.last_int(node)) == ("central", 0)


def test_every_key_builder_has_a_spelled_out_example():
    builders = {
        name
        for name, fn in inspect.getmembers(keys, inspect.isfunction)
        if fn.__module__ == keys.__name__ and not name.startswith("_")
    }
    assert {name for name, _, _ in KEY_CASES} == builders - KEY_HELPERS


@pytest.mark.parametrize(("name", "args", "expected"), KEY_CASES, ids=[c[0] for c in KEY_CASES])
def test_key_builders_spell_the_documented_keys(name, args, expected):
    assert getattr(keys, name)(*args) == expected


def test_the_concrete_builders_cover_exactly_the_documented_key_space():
    patterns = documented_key_patterns()
    assert len(patterns) == len(CONCRETE_BUILDERS) == 12
    args = {name: a for name, a, _ in KEY_CASES}
    covered = set()
    for name in CONCRETE_BUILDERS:
        key = getattr(keys, name)(*args[name])
        if name == "alive":  # a node's prefix: its processes declare <prefix>/<incarnation>
            key += "/i3fa"
        matches = [p.pattern for p in patterns if p.match(key)]
        assert len(matches) == 1, (name, key, matches)
        covered.update(matches)
    assert covered == {p.pattern for p in patterns}


def ke(key: str) -> zenoh.KeyExpr:
    return zenoh.KeyExpr(key)


def test_wildcard_keys_include_exactly_the_keys_they_subscribe_to():
    r = "r1"
    assert ke(keys.sense_all(r)).includes(ke(keys.sense(r, 0)))
    assert ke(keys.sense_all(r)).includes(ke(keys.sense(r, 10**6)))
    assert not ke(keys.sense_all(r)).includes(ke(keys.sense("r2", 0)))
    assert not ke(keys.sense_all(r)).includes(ke(keys.command(r, 0)))
    for to in ([3], [1, 3], [3, 9], [1, 3, 9], [2, 3, 4, 5, 6]):  # 3 first, last, inside
        assert ke(keys.plans_to(r, 3)).includes(ke(keys.plan(r, 4, to)))
        assert ke(keys.plans_from(r, 4)).includes(ke(keys.plan(r, 4, to)))
        assert ke(keys.plans_every(r)).includes(ke(keys.plan(r, 4, to)))
    for to in ([4], [13], [1, 33], [30, 31]):  # 3 is the sender, or a digit of a recipient
        assert not ke(keys.plans_to(r, 3)).includes(ke(keys.plan(r, 3, to)))
    assert not ke(keys.plans_from(r, 4)).includes(ke(keys.plan(r, 3, [4])))
    assert not ke(keys.plans_to(r, 3)).includes(ke(keys.plan("r2", 4, [3])))
    assert not ke(keys.plans_every(r)).includes(ke(keys.sense(r, 4)))
    assert ke(keys.coop_rounds_to(r, 3)).includes(ke(keys.coop_round(r, 4, [2, 3])))
    assert ke(keys.coop_rounds_from(r, 4)).includes(ke(keys.coop_round(r, 4, [3])))
    assert not ke(keys.coop_rounds_to(r, 3)).includes(ke(keys.plan(r, 4, [3])))
    assert not ke(keys.plans_to(r, 3)).includes(ke(keys.coop_round(r, 4, [3])))
    assert ke(keys.command_all(r)).includes(ke(keys.command(r, 5)))
    assert not ke(keys.command_all(r)).includes(ke(keys.sense(r, 5)))
    for role, node in [("agent", 3), ("plant", -1), ("central", -1)]:
        assert ke(keys.stats_all(r)).includes(ke(keys.stats(r, role, node)))
        assert not ke(keys.stats_all(r)).includes(ke(keys.alive(r, role, node)))
        token = f"{keys.alive(r, role, node)}/i0a1"  # one per process (Bus.declare_token)
        assert ke(keys.alive_all(r, role)).includes(ke(token))
        assert keys.token_node(token) == keys.alive(r, role, node)
    assert not ke(keys.alive_all(r, "agent")).includes(ke(keys.alive(r, "plant", 0) + "/i1"))
    assert not ke(keys.stats_all(r)).includes(ke(keys.truth(r)))


run_ids = st.from_regex(r"[A-Za-z0-9_-]{1,64}", fullmatch=True)
ids_upto_a_million = st.integers(0, 10**6)


@FAST
@given(
    # "sat" itself is pinned by test_sat_of_finds_the_satellite_when_the_run_id_is_sat
    run=run_ids.filter(lambda run: run != "sat"),
    sat=ids_upto_a_million,
    other=ids_upto_a_million,
    node=st.one_of(st.just(-1), ids_upto_a_million),
    role=st.sampled_from([str(r) for r in NODE_ROLES]),
)
def test_sat_of_and_last_int_invert_the_key_builders(run, sat, other, node, role):
    assert keys.check_run(run) == run
    assert keys.sat_of(keys.sense(run, sat)) == sat
    assert keys.sat_of(keys.command(run, sat)) == sat
    assert keys.sat_of(keys.plan(run, sat, [other])) == sat
    assert keys.plan(run, sat, [other, sat + 1]).endswith(
        "/plan/" + "/".join(map(str, sorted({other, sat + 1})))
    )
    assert keys.last_int(keys.stats(run, role, node)) == node
    assert keys.last_int(keys.alive(run, role, node)) == node
    for key in (keys.sense(run, sat), keys.command(run, sat), keys.truth(run), keys.control(run)):
        assert keys.last_int(key) is None
    for key in (keys.truth(run), keys.control(run), keys.alive(run, role, node)):
        assert keys.sat_of(key) is None


def test_sat_of_finds_the_satellite_when_the_run_id_is_sat():
    run = keys.check_run("sat")  # a legal run id
    assert keys.sat_of(keys.sense(run, 5)) == 5
    assert keys.sat_of(keys.plan(run, 3, [4])) == 3


@pytest.mark.parametrize(
    "key",
    ["", "ringmpc", "ringmpc/r1/sat", "ringmpc/r1/sat/", "ringmpc/r1/sat/x/cmd", "sat/-/sense"],
    ids=repr,
)
def test_sat_of_returns_none_for_keys_without_a_satellite_id(key):
    assert keys.sat_of(key) is None


@pytest.mark.parametrize(
    "key", ["", "ringmpc/r1/truth", "ringmpc/r1/plan/", "ringmpc/r1/x"], ids=repr
)
def test_last_int_returns_none_for_keys_without_a_trailing_integer(key):
    assert keys.last_int(key) is None


def test_a_plan_key_needs_a_recipient():
    with pytest.raises(ValueError, match="recipient"):
        keys.plan("r1", 3, [])


@pytest.mark.parametrize(
    "run",
    [
        "a/b",
        "/",
        "run/",
        "*",
        "**",
        "run*",
        "a b",
        " ",
        " run",
        "run ",
        "",
        "x" * 65,
        "run\n",
        "\nrun",
        "run\t",
        "run.1",
        "run$",
        "run?",
        "run#",
        "rün",
    ],
    ids=repr,
)
def test_check_run_rejects_run_ids_that_could_break_a_key(run):
    with pytest.raises(ValueError):
        keys.check_run(run)


@pytest.mark.parametrize("run", ["a", "Z", "0", "-", "_", "run_2026-12-13", "x" * 64], ids=repr)
def test_check_run_accepts_run_ids_of_letters_digits_dash_and_underscore(run):
    assert keys.check_run(run) == run


@FAST
@given(run=run_ids)
def test_check_run_accepts_every_run_id_the_pattern_allows(run):
    assert keys.check_run(run) == run


@FAST
# a trailing newline is pinned by test_check_run_rejects_run_ids_that_could_break_a_key
@given(run=st.text(max_size=80).filter(lambda run: not run.endswith("\n")))
def test_check_run_rejects_everything_outside_the_pattern(run):
    allowed = re.fullmatch(r"[A-Za-z0-9_-]{1,64}", run) is not None
    if allowed:
        assert keys.check_run(run) == run
    else:
        with pytest.raises(ValueError):
            keys.check_run(run)


def test_a_config_s_field_types_nested_too_are_resolved_once_and_reused():
    from ringmpc.agents.configs import AgentNodeConfig
    from ringmpc.messages.typed import field_types, from_jsonable, resolve_types, to_jsonable
    from ringmpc.orchestrator.scenario import Scenario, build

    field_types.cache_clear()
    resolve_types(AgentNodeConfig)
    resolved = field_types.cache_info()
    assert resolved.currsize >= 2, "AgentNodeConfig and the MpcParams inside it"
    config = AgentNodeConfig(kind="dmpc-is", neighbors=2, params=build(Scenario()).params)
    assert from_jsonable(AgentNodeConfig, to_jsonable(config), "agent.json") == config
    read = field_types.cache_info()
    assert read.misses == resolved.misses, "read back with no type resolved again"
    assert read.hits >= resolved.hits + 2, "the resolved types were the ones used"
