"""`ringmpc swarm --secure`: per-run Zenoh users and ACL on the swarm's own router, with real
processes on loopback. The link-level rules are tested in tests/test_secure_links.py."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
import zenoh

from ringmpc.messages import keys
from ringmpc.messages.schemas import Command
from ringmpc.messages.security import client_auth
from ringmpc.messages.transport import Bus, client_config
from ringmpc.orchestrator.sim.runner import run_in_process
from ringmpc.orchestrator.swarm.supervisor import Swarm, SwarmOptions, run_swarm
from tests.cli_main import ringmpc_in_process as ringmpc
from tests.swarm_equal import assert_traces_equal
from tests.swarm_watch import run_beside
from tests.test_swarm import kill_all, port_open, processes_with, small


class Rogue(threading.Thread):
    """An authenticated agent-3 that keeps commanding satellite 4 while the swarm runs."""

    def __init__(self, swarm: Swarm):
        super().__init__(daemon=True)
        self.swarm, self.done, self.sent = swarm, threading.Event(), 0

    def run(self) -> None:
        while not self.swarm.endpoint and not self.done.is_set():
            time.sleep(0.01)
        creds = self.swarm.credentials
        extra = client_auth(creds, "agent-3") if creds is not None else None
        with zenoh.open(client_config(self.swarm.endpoint, extra)) as session:
            bus = Bus(session, publishers=creds is None)  # as a secured agent puts: plainly
            bogus = Command(
                step=999_999, sat=4, accel_rtn_m_s2=np.full(3, 1e-3), setpoint_theta_rad=0.0,
                solve_s=0.0, qp_path="clarabel",
            )  # fmt: skip
            while not self.done.is_set():
                bus.put(keys.command(self.swarm.run_id, 4), bogus)
                self.sent += 1
                time.sleep(0.01)
            bus.close()


def run_with_rogue(tmp_path, secure: bool):
    scenario = small("dmpc-is", steps=150)
    out = tmp_path / ("secure" if secure else "open")
    swarm = Swarm(scenario, out, SwarmOptions(viewer="none", secure=secure))
    rogue = Rogue(swarm)
    result = run_beside(swarm, rogue, join_s=30, stop=rogue.done.set)
    return scenario, swarm, result, rogue


@pytest.mark.swarm
@pytest.mark.parametrize("secure", [False, True])
def test_a_put_on_another_satellites_command_key_is_denied(tmp_path, secure):
    scenario, swarm, result, rogue = run_with_rogue(tmp_path, secure)
    assert result["complete"] and rogue.sent > 20
    reached = result["messaging"]["nodes"]["plant-0"]["late_commands"]
    if not secure:
        assert reached > 20, "open: the rogue's commands reach the plant (the control)"
        return
    assert result["messaging"]["secure"] is True
    assert reached == 0, "secured: agent-3 may not put on satellite 4 command key"
    # ... and the secured run is the in-process run, bit for bit
    expected = run_in_process(scenario).traces
    assert_traces_equal(swarm.out_dir, expected)
    # the credentials are nowhere in the run folder and their directory is gone
    passwords = [swarm.credentials.password(u).encode() for u in swarm.credentials.users]
    for path in swarm.out_dir.rglob("*"):
        if path.is_file():
            data = path.read_bytes()
            assert not any(p in data for p in passwords), f"a password in {path}"
    assert not any(p.encode() in repr(result).encode() for p in map(bytes.decode, passwords))
    assert swarm.secured is not None and not __import__("os").path.exists(swarm.secured.dir)
    assert not port_open(int(swarm.endpoint.rsplit(":", 1)[1]))


@pytest.mark.swarm
@pytest.mark.parametrize("kind", ["centmpc", "fd-mpc", "dmpc-coop"])
def test_the_secured_swarm_equals_the_in_process_run(tmp_path, kind):
    scenario = small(kind, steps=12)
    result = run_swarm(scenario, tmp_path, SwarmOptions(viewer="save", secure=True))
    kill_all(processes_with(result["messaging"]["run_id"]))
    assert result["complete"] and result["messaging"]["rejected"] == 0
    expected = run_in_process(scenario).traces
    assert_traces_equal(tmp_path, expected)
    assert result["messaging"]["nodes"]["viewer-0"]["truths"] == 13, "the viewer may watch"


def test_secure_with_an_external_router_is_refused(tmp_path):
    proc = ringmpc(
        "swarm", "--secure", "--connect", "tcp/127.0.0.1:7447", "--steps", "2",
        "--out", str(tmp_path / "never"),
    )  # fmt: skip
    err = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(err) == 1 and "--secure" in err[0], proc.stderr
    assert not (tmp_path / "never").exists()
