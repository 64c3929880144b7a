"""`ringmpc credentials`: a secured deployment by hand (a router from the generated zenohd
config, the plant and agents as `ringmpc` node commands with their .env files)."""

from __future__ import annotations

import os
import stat
import subprocess
import sys

import pytest
import zenoh

from ringmpc.messages.transport import free_loopback_port
from ringmpc.plant.trace_file import load_traces
from tests.cli_main import ringmpc_in_process as ringmpc
from tests.test_claiming import ROOT, SCENARIO
from tests.test_swarm import stop_processes


def env_file(path) -> dict[str, str]:
    return dict(line.split("=", 1) for line in path.read_text().splitlines())


@pytest.mark.swarm
def test_generated_credentials_run_a_secured_swarm_by_hand(tmp_path):
    scenario = tmp_path / "s.toml"
    scenario.write_text(SCENARIO.format(steps=6))
    port = free_loopback_port()
    creds = tmp_path / "creds"
    proc = ringmpc(
        "credentials", "--scenario", str(scenario), "--run", "byhand", "--out", str(creds),
        "--listen", f"tcp/127.0.0.1:{port}",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    files = sorted(p.name for p in creds.iterdir())
    users = ["agent-0", "agent-1", "agent-2", "agent-3", "agent-4", "agent-7", "orchestrator"]
    users += ["operator", "plant", "viewer"]
    assert files == sorted([f"{u}.env" for u in users] + ["router.json5", "zenoh-users.txt"])
    assert stat.S_IMODE(creds.stat().st_mode) == 0o700
    assert all(stat.S_IMODE(p.stat().st_mode) == 0o600 for p in creds.iterdir())
    passwords = [env_file(creds / f"{u}.env")["RINGMPC_ZENOH_PASSWORD"] for u in users]
    assert not any(p in proc.stdout + proc.stderr for p in passwords), "nothing printed"

    endpoint = f"tcp/127.0.0.1:{port}"
    common = ["--scenario", str(scenario), "--run", "byhand", "--connect", endpoint]
    procs = []
    with zenoh.open(zenoh.Config.from_file(str(creds / "router.json5"))):
        try:
            env = {k: v for k, v in os.environ.items() if not k.startswith("RINGMPC_ZENOH")}

            def start(name, args):
                child_env = env | env_file(creds / f"{name}.env")
                cmd = [sys.executable, "-m", "ringmpc.orchestrator", *args]
                with open(tmp_path / f"{name}.log", "wb") as log:
                    procs.append(
                        subprocess.Popen(cmd, cwd=ROOT, env=child_env, stdout=log, stderr=log)
                    )

            start("plant", ["plant", *common, "--out", str(tmp_path / "out")])
            for sat in (0, 1, 2, 3, 4, 7):
                start(f"agent-{sat}", ["agent", *common, "--sat", str(sat)])
            assert procs[0].wait(120) == 0, (tmp_path / "plant.log").read_text()[-800:]
        finally:
            stop_processes(procs)
    _traces, meta = load_traces(tmp_path / "out" / "swarm_traces.npz")
    assert meta["status"] == "complete" and sum(meta["deadline_misses"]) == 0
    for log in tmp_path.glob("*.log"):
        assert not any(p in log.read_text() for p in passwords), log


def test_credentials_never_overwrite(tmp_path):
    scenario = tmp_path / "s.toml"
    scenario.write_text(SCENARIO.format(steps=6))
    (tmp_path / "creds").mkdir()
    proc = ringmpc(
        "credentials", "--scenario", str(scenario), "--run", "x", "--out", str(tmp_path / "creds")
    )
    err = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(err) == 1 and "--out" in err[0], proc.stderr
    assert not list((tmp_path / "creds").iterdir())
