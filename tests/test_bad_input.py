"""Bad input is refused before anything starts: exit 2, one line naming the field and what is
allowed, no traceback, no file written, no process started. The cases an outside tester
found, then a property test that throws random and hostile scenario files and flags at
`run` and `swarm`."""

from __future__ import annotations

import json
import math
import os
import socket

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ringmpc.messages.transport import free_loopback_port
from tests.cli_main import ringmpc_in_process as ringmpc
from tests.test_swarm import processes_with

TINY = ["--sats", "6", "--deorbit", "1", "--steps", "2"]


def assert_refused(proc, named: str, out=None) -> None:
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert len(lines) == 1 and named in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr and proc.stdout == ""
    if out is not None:
        assert not out.exists(), "nothing may be written on bad input"


def write(tmp_path, text: str | bytes):
    path = tmp_path / "s.toml"
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    return path


FOUND = [
    ("[orbit]\naltitude_m = nan\n", "orbit.altitude_m"),
    ("[orbit]\ninclination_deg = inf\n", "orbit.inclination_deg"),
    ("[orbit]\naltitude_m = 1.0\n", "orbit.altitude_m"),
    ("[controller]\ndt_s = -inf\n", "controller.dt_s"),
    ("[ring]\nsatellites = 100000000\n", "ring.satellites"),
    ("[run]\nsteps = 1000000000\n", "run.steps"),
    ("[ring]\nsatellites = 5000\n[run]\nsteps = 100000\n", "run.steps"),
    ("[controller]\nhorizon = 10000000\n", "controller.horizon"),
    ("[ring]\nseed = -1\n", "ring.seed"),
    ("[faults]\nseed = -5\n", "faults.seed"),
    ("[ring]\nsatellites = 6\ndeorbit = 0\n[controller]\nneighbors = 6\n", "controller.neighbors"),
    ("[faults]\nlink_delay_steps = 400\n", "faults.link_delay_steps"),
    (
        '[controller]\nkind = "dmpc-coop"\n[faults]\nlink_delay_steps = 1\n',
        "faults.link_delay_steps: must be 0 for dmpc-coop",
    ),
    ("[faults]\nlink_drop = nan\n", "faults.link_drop"),
    ("[plant]\nrtol = 0.5\n", "plant.rtol"),
    ('[controller]\ncoop_edges = "both"\n', "controller.coop_edges: must be one of holder"),
    ("[controller]\ncoop_drift = 1.5\n", "controller.coop_drift: must lie in [0, 1]"),
    ("[controller]\ncoop_drift_filter = 0\n", "controller.coop_drift_filter"),
    (
        '[controller]\ncoop_drift = 0.5\ncoop_edges = "each-end"\n',
        "controller.coop_drift: must be 0 unless controller.coop_edges is 'holder'",
    ),
    (
        "[controller]\ntolerance = 1e-5\niterations = 10\nmin_iterations = 11\n",
        "controller.min_iterations: must be at most controller.iterations (10), got 11",
    ),
    (
        "[controller]\nmin_iterations = 4\n",
        "controller.min_iterations: must be 0 unless controller.tolerance is set, got 4",
    ),
]


@pytest.mark.parametrize(("text", "named"), FOUND, ids=[n for _, n in FOUND])
def test_each_found_bad_scenario_is_refused_naming_the_field(tmp_path, text, named):
    out = tmp_path / "never"
    assert_refused(
        ringmpc("run", "--scenario", str(write(tmp_path, text)), "--out", str(out)), named, out
    )


def test_a_binary_scenario_file_is_refused(tmp_path):
    out = tmp_path / "never"
    path = write(tmp_path, bytes(range(256)) * 4)
    assert_refused(ringmpc("run", "--scenario", str(path), "--out", str(out)), "UTF-8", out)


@pytest.mark.parametrize(
    ("flags", "named"),
    [
        (["--seed", "-3"], "--seed"),
        (["--sats", "6", "--deorbit", "0", "--neighbors", "6"], "--neighbors"),
        (["--sats", "100000000"], "--sats"),
        (["--steps", "999999999"], "--steps"),
    ],
)
def test_bad_flags_are_refused_by_run_and_swarm(tmp_path, flags, named):
    for verb in ("run", "swarm"):
        out = tmp_path / verb
        assert_refused(ringmpc(verb, *flags, "--out", str(out)), named, out)


@pytest.mark.parametrize("value", ["inf", "nan", "0", "-1", "1e9"])
def test_a_deadline_must_be_finite_and_sane(tmp_path, value):
    out = tmp_path / "never"
    assert_refused(
        ringmpc("swarm", *TINY, "--deadline-s", value, "--out", str(out)), "--deadline-s", out
    )


def test_an_out_that_is_a_file_or_cannot_be_written_is_refused(tmp_path):
    a_file = tmp_path / "file"
    a_file.write_text("keep me")
    for verb in ("run", "swarm"):
        assert_refused(ringmpc(verb, *TINY, "--out", str(a_file)), "--out")
        assert_refused(ringmpc(verb, *TINY, "--out", str(a_file / "sub")), "--out")
        assert_refused(ringmpc(verb, *TINY, "--out", "/sys/ringmpc-run"), "--out")
    assert a_file.read_text() == "keep me"


def test_a_connect_to_a_port_nothing_listens_on_is_refused_at_once(tmp_path):
    port = free_loopback_port()
    with socket.socket() as s:
        assert s.connect_ex(("127.0.0.1", port)) != 0, "nothing listens there"
    out = tmp_path / "never"
    proc = ringmpc(
        "swarm", *TINY, "--connect", f"tcp/127.0.0.1:{port}", "--connect-timeout-s", "1",
        "--out", str(out),
    )  # fmt: skip
    assert_refused(proc, "--connect", out)
    assert "no router answers" in proc.stderr


def test_a_dry_run_checks_and_writes_nothing(tmp_path):
    out = tmp_path / "never"
    for verb in ("run", "swarm"):
        proc = ringmpc(verb, *TINY, "--dry-run", "--out", str(out))
        assert proc.returncode == 0 and "valid" in proc.stdout, proc.stderr
        assert not out.exists()


# The property test --------------------------------------------------------------------

HOSTILE = st.one_of(
    st.sampled_from([math.nan, math.inf, -math.inf, -1, 0, -1e300, 1e300, 2**70, -(2**70)]),
    st.sampled_from(["", "x", "1", True, [1], [math.nan]]),
)
# (field, valid values kept small so the accepted runs stay fast)
FIELDS = {
    ("orbit", "altitude_m"): st.floats(300e3, 2000e3),
    ("orbit", "inclination_deg"): st.floats(0, 180),
    ("orbit", "raan_deg"): st.floats(-360, 360),
    ("ring", "satellites"): st.integers(4, 10),
    ("ring", "deorbit"): st.integers(0, 2),
    ("ring", "seed"): st.integers(0, 2**40),
    ("controller", "kind"): st.sampled_from(["fd-mpc", "dmpc-is", "centmpc"]),
    ("controller", "neighbors"): st.sampled_from([2, 4]),
    ("controller", "horizon"): st.integers(1, 12),
    ("controller", "dt_s"): st.floats(10, 1000),
    ("controller", "thrust_n"): st.floats(1e-3, 1.0),
    ("controller", "alpha_u"): st.floats(1e-4, 1.0),
    ("run", "steps"): st.integers(1, 2),
    ("plant", "rtol"): st.sampled_from([1e-8, 1e-10]),
    ("faults", "link_drop"): st.floats(0, 1),
    ("faults", "link_delay_steps"): st.integers(0, 1),
    ("faults", "seed"): st.integers(0, 100),
}


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return (
            "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
        )
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, str):
        return json.dumps(v)
    return str(v)


@st.composite
def scenario_files(draw) -> str:
    chosen = draw(st.lists(st.sampled_from(sorted(FIELDS)), min_size=1, max_size=6, unique=True))
    sections: dict[str, list[str]] = {}
    for section, name in chosen:
        hostile = draw(st.integers(0, 3)) == 0  # one field in four: enough files stay valid
        value = draw(HOSTILE if hostile else FIELDS[(section, name)])
        sections.setdefault(section, []).append(f"{name} = {toml_value(value)}")
    # small unless drawn otherwise, so an accepted file runs in a blink
    small = ((("ring", "satellites"), 6), (("ring", "deorbit"), 1), (("run", "steps"), 2))
    for (section, name), value in small:
        if (section, name) not in chosen:
            sections.setdefault(section, []).append(f"{name} = {value}")
    if draw(st.integers(0, 9)) == 0:
        sections.setdefault(draw(st.sampled_from(["ring", "nonsense"])), []).append("bogus = 1")
    return "".join(f"[{s}]\n" + "\n".join(lines) + "\n" for s, lines in sections.items())


FLAGS = st.lists(
    st.sampled_from([
        ["--sats", "0"], ["--sats", "-4"], ["--steps", "nan"], ["--neighbors", "3"],
        ["--link-drop", "inf"], ["--link-drop", "0.2"], ["--seed", "-1"], ["--seed", "7"],
        ["--deorbit", "1"], ["--controller", "pid"], ["--link-delay", "1"], ["--crash", "x@y"],
    ]),
    max_size=2,
)  # fmt: skip


def check_outcome(proc, out, verb: str) -> str:
    assert "Traceback" not in proc.stderr
    if proc.returncode == 2:
        assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
        assert not out.exists()
        return "refused"
    assert proc.returncode == 0, (proc.returncode, proc.stderr)
    if verb == "run":
        result = json.loads((out / "result.json").read_text())
        assert all(math.isfinite(v) for v in result["position_error_km"].values())
        assert math.isfinite(result["total_input"])
    else:  # --dry-run: nothing written
        assert not out.exists()
    return "accepted"


TRIED: dict[str, int] = {"refused": 0, "accepted": 0}


@settings(
    max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(text=scenario_files(), flags=FLAGS, verb=st.sampled_from(["run", "swarm"]))
def test_random_and_hostile_input_is_run_or_refused_in_one_line(
    tmp_path_factory, text, flags, verb
):
    tmp = tmp_path_factory.mktemp("case")
    path = write(tmp, text)
    out = tmp / "out"
    extra = ["--dry-run"] if verb == "swarm" else []  # a swarm per example would take hours
    proc = ringmpc(
        verb,
        "--scenario",
        str(path),
        *[f for pair in flags for f in pair],
        *extra,
        "--out",
        str(out),
    )
    TRIED[check_outcome(proc, out, verb)] += 1
    assert not processes_with(f"--run r{os.getpid()}-"), "no swarm was started"


def test_the_property_test_saw_both_outcomes():
    """Run after the property test (file order): it must have exercised both branches."""
    if sum(TRIED.values()) == 0:
        pytest.skip("the property test did not run in this session")
    print(f"bad-input property test: {TRIED}")
    # accepted files are the rarer draw: 3-20 of 120 seen over many runs, so more than 5 failed
    # once by chance; two show the branch is reached without betting on the draw
    assert TRIED["refused"] > 10 and TRIED["accepted"] >= 2, TRIED
