"""docs/PROTOCOL.md is enough to join a run: a client that knows only zenoh, msgpack and the
document (no ringmpc import, no numpy) watches a live swarm chosen by `--run`, and what it
decodes is what the swarm wrote."""

from __future__ import annotations

import json
import secrets
import subprocess
import sys

import pytest

from ringmpc.messages.transport import free_loopback_port
from ringmpc.orchestrator.sim.results import read_traces
from tests.test_swarm import ROOT, kill_all, processes_with

pytestmark = pytest.mark.swarm  # every test here starts processes

# Written from docs/PROTOCOL.md alone.
CLIENT = r"""
import json, struct, sys
import msgpack, zenoh

endpoint, run = sys.argv[1], sys.argv[2]
seen = {"truth": {}, "applied": {}, "sense": 0, "plan": 0, "cmd": 0, "stop": None}

def floats(raw):
    return list(struct.unpack("<%dd" % (len(raw) // 8), raw))

def on_truth(sample):
    m = msgpack.unpackb(bytes(sample.payload.to_bytes()), raw=False)
    assert m["v"] == 8 and m["t"] == "truth"
    assert len(m["links"]) == 0  # ideal links: no rows (a row is 5 float64s)
    eci = floats(m["eci_m"])
    assert len(eci) == 6 * len(m["ids"]) and len(m["cyl"]) == 8 * 6 * len(m["ids"])
    rows = {sat: eci[6 * i : 6 * i + 6] for i, sat in enumerate(m["ids"])}
    seen["truth"][m["step"]] = {str(s): r[0] for s, r in rows.items()}  # x_eci_m
    accel = floats(m["applied_accel_rtn_m_s2"])
    assert len(m["applied_setpoint_theta_rad"]) == 8 * len(m["applied_ids"])
    assert m["applied_solve_s"] >= 0 and m["applied_fallbacks"] >= 0
    applied = {str(s): accel[3 * i + 1] for i, s in enumerate(m["applied_ids"])}
    seen["applied"][m["step"]] = applied  # along-track, over the step before

def on_sat(sample):
    m = msgpack.unpackb(bytes(sample.payload.to_bytes()), raw=False)
    assert m["v"] == 8
    if m["t"] == "sense":
        assert len(m["own"]) == 48 and len(m["neighbor_states"]) == 48 * len(m["neighbor_ids"])
        assert len(m["links"]) == 0 and m["link_schedule"] is None  # ideal links, none injected
        theta = floats(m["own"])[1]
        assert 0.0 <= theta < 6.283185307179587
    elif m["t"] == "plan":
        key = str(sample.key_expr)
        assert len(m["states"]) % 48 == 0 and "/sat/%d/plan/" % m["sender"] in key
        assert all(to.isdigit() for to in key.split("/plan/")[1].split("/"))
    elif m["t"] == "cmd":
        assert len(floats(m["accel_rtn_m_s2"])) == 3
        assert m["qp_path"] in ("unconstrained", "clarabel", "fallback")
        assert m["rounds"] == 0 and m["residual_rad"] == 0.0  # DMPC-IS does not iterate
    seen[m["t"]] += 1

def on_control(sample):
    m = msgpack.unpackb(bytes(sample.payload.to_bytes()), raw=False)
    if m["t"] == "control" and m["action"] == "stop":
        seen["stop"] = m["reason"]

conf = zenoh.Config()
conf.insert_json5("mode", json.dumps("client"))
conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
with zenoh.open(conf) as session:
    subs = [
        session.declare_subscriber(f"ringmpc/{run}/truth", on_truth),
        session.declare_subscriber(f"ringmpc/{run}/sat/**", on_sat),
        session.declare_subscriber(f"ringmpc/{run}/control", on_control),
    ]
    print("ready", flush=True)
    import time
    until = time.monotonic() + 120
    while seen["stop"] is None and time.monotonic() < until:
        time.sleep(0.05)
ours = ("agents", "plant", "messages", "orchestrator", "numpy")
assert not [m for m in sys.modules if m.split(".")[0] in ours], "the document alone"
print(json.dumps(seen))
"""


def test_a_client_written_from_the_document_watches_a_live_swarm(tmp_path):
    run = f"doc-{secrets.token_hex(3)}"
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    # the client needs the router first: an external one, as a third party would have
    router = subprocess.Popen(
        [sys.executable, "-m", "ringmpc.orchestrator.swarm.router_node", "--listen", endpoint],
        cwd=ROOT, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    client = swarm = None
    try:
        assert "listening" in router.stderr.readline()
        client = subprocess.Popen(
            [sys.executable, "-c", CLIENT, endpoint, run],
            cwd=tmp_path, stdout=subprocess.PIPE, text=True,
        )  # fmt: skip
        assert client.stdout.readline().strip() == "ready"
        out = tmp_path / "swarm"
        swarm = subprocess.run(
            [sys.executable, "-m", "ringmpc", "swarm", "--run", run, "--connect", endpoint,
             "--sats", "6", "--deorbit", "1", "--steps", "12", "--viewer", "none",
             "--out", str(out)],
            cwd=ROOT, capture_output=True, text=True, timeout=180,
        )  # fmt: skip
        assert swarm.returncode == 0, swarm.stderr
        stdout, _ = client.communicate(timeout=60)
        assert client.returncode == 0, stdout
        seen = json.loads(stdout.strip().splitlines()[-1])
    finally:
        for proc in (client, router):
            if proc is not None and proc.poll() is None:
                proc.terminate()
                proc.wait(10)
            for stream in (proc.stdout, proc.stderr) if proc is not None else ():
                if stream is not None:
                    stream.close()
        kill_all(processes_with(f"--run {run}"))
    assert seen["stop"] == "complete"
    assert sorted(map(int, seen["truth"])) == list(range(13)), "every step's truth"
    assert seen["sense"] == seen["cmd"] == 5 * 12 and seen["plan"] > 0
    traces = read_traces(out / "traces.csv")
    for step, rows in seen["truth"].items():
        for sat, x in rows.items():
            at = (traces["step"] == int(step)) & (traces["sat"] == int(sat))
            assert traces["x_eci_m"][at][0] == x, "decoded bit for bit"
    assert seen["applied"]["0"] == {}, "nothing was applied before step 0"
    for step in range(1, 13):
        applied = seen["applied"][str(step)]
        assert len(applied) == 5, "each survivor's command of the step before"
        for sat, a in applied.items():
            at = (traces["step"] == step - 1) & (traces["sat"] == int(sat))
            assert traces["a_t_m_s2"][at][0] == a
    result = json.loads((out / "result.json").read_text())
    assert result["messaging"]["run_id"] == run


def test_the_page_states_the_schema_version_and_every_type_tag_the_codec_has():
    import re

    from ringmpc.messages.schemas import MESSAGE_TYPES, SCHEMA_VERSION

    page = (ROOT / "docs" / "PROTOCOL.md").read_text()
    assert re.search(r"schema version, now \*\*(\d+)\*\*", page).group(1) == str(SCHEMA_VERSION)
    assert f'm["v"] == {SCHEMA_VERSION}' in CLIENT
    tags = re.search(r"\| `t` \| the type tag: (.*) \|", page).group(1)
    assert set(re.findall(r"`([a-z-]+)`", tags)) == {str(kind) for kind in MESSAGE_TYPES}
