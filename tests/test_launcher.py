"""Nodes forked from the warm server behave as the processes they replace (`python -m ...`):
their own argv, environment, log, session and title; Popen's exit statuses; a server that
imported the heavy modules once (orchestrator/swarm/launcher.py)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from orchestrator.swarm.launcher import ForkedProcess

PROBE = ["-m", "tests.forked_probe"]


def lines(log: Path) -> dict[str, str]:
    return dict(line.partition(" ")[::2] for line in log.read_text().splitlines())


def wait_for_output(log: Path, timeout_s: float = 30.0) -> None:
    until = time.monotonic() + timeout_s
    while time.monotonic() < until:
        if log.exists() and "preloaded-numpy" in log.read_text():
            return
        time.sleep(0.02)
    raise AssertionError(f"no output in {log} within {timeout_s} s")


def test_a_forked_node_gets_its_argv_env_log_session_and_exit_status(tmp_path):
    log = tmp_path / "probe.log"
    proc = ForkedProcess([*PROBE, "exit", "3"], {"PROBE": "yes"}, log)
    assert proc.wait(30) == 3 and proc.returncode == 3 and proc.poll() == 3
    seen = lines(log)
    assert seen["argv"] == "['exit', '3']"
    assert seen["probe-env"] == "yes", "its environment is the one given, nothing else"
    assert seen["own-session"] == "True", "its own session: a signal reaches it only from us"
    assert seen["stdin"] == os.devnull
    assert "to-stderr" in seen, "stderr goes to the log too"
    assert seen["preloaded-numpy"] == "True", "the server imported numpy; the child did not"


def test_a_forked_node_has_the_environment_it_is_given_and_not_ours(tmp_path, monkeypatch):
    monkeypatch.setenv("PROBE", "the orchestrator's")
    log = tmp_path / "probe.log"
    assert ForkedProcess([*PROBE, "exit", "0"], {}, log).wait(30) == 0
    assert lines(log)["probe-env"] == "<unset>"


def test_ps_shows_the_command_line_it_would_have_had(tmp_path):
    log = tmp_path / "probe.log"
    proc = ForkedProcess([*PROBE, "wait", "--run", "r1-x"], {}, log)
    try:
        wait_for_output(log)
        title = Path(f"/proc/{proc.pid}/cmdline").read_bytes().replace(b"\0", b" ").strip()
        assert title.decode() == f"{sys.executable} -m tests.forked_probe wait --run r1-x"
    finally:
        proc.kill()
        proc.wait(30)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_a_signal_ends_it_with_popens_negative_status(tmp_path, sig):
    log = tmp_path / "probe.log"
    proc = ForkedProcess([*PROBE, "wait"], {}, log)
    try:
        wait_for_output(log)
        with pytest.raises(subprocess.TimeoutExpired):
            proc.wait(0.2)
        assert proc.poll() is None
        proc.send_signal(sig)
        assert proc.wait(30) == -sig
        proc.send_signal(signal.SIGTERM)  # a no-op once it is gone, as Popen's is
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(30)


def test_only_python_m_commands_can_be_forked(tmp_path):
    with pytest.raises(ValueError, match="-m"):
        ForkedProcess(["tests/forked_probe.py"], {}, tmp_path / "x.log")
