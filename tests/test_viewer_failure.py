"""The viewer is an observer: when it cannot start or dies, the run goes on to the end.

Each test breaks the viewer for real (a recording path that cannot be created, a SIGKILL of
the viewer process mid-run) and checks the run's metrics against a run without a viewer.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from ringmpc.messages.names import Role
from ringmpc.orchestrator.scenario import Scenario
from ringmpc.orchestrator.sim.runner import run_in_process
from ringmpc.orchestrator.swarm.supervisor import Swarm, SwarmOptions, run_swarm
from tests.swarm_watch import AtStep, run_beside
from tests.test_swarm import kill_all, processes_with

pytestmark = pytest.mark.swarm  # every test here starts processes

ROOT = Path(__file__).resolve().parents[1]
FLAGS = ["--sats", "8", "--deorbit-ids", "2,5", "--steps", "6", "--controller", "dmpc-is"]


def small(steps: int) -> Scenario:
    return (
        Scenario()
        .replace("ring", satellites=8, deorbit_ids=[2, 5], deorbit=2)
        .replace("controller", kind="dmpc-is")
        .replace("run", steps=steps)
    )


def block_recording(out: Path) -> None:
    """A directory where the recording file should go: Rerun cannot create the file."""
    (out / "recording.rrd").mkdir(parents=True)


def metrics(result: dict) -> tuple:
    return (result["position_error_km"]["mean"], result["total_input"], result["delta_v_m_s"])


def warnings(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if "warning: the viewer failed" in line]


def assert_complete_without_the_viewer(result, scenario, steps, reason, stderr) -> None:
    """The run went to the end, says why its viewer failed, warned once, and its metrics are
    those of a run without a viewer."""
    from ringmpc.orchestrator.sim.results import summarize

    assert result["complete"] is True
    assert result["messaging"]["steps_completed"] == steps
    viewer = result["viewer"]
    assert viewer["status"] == "failed" and reason in viewer["reason"], viewer
    assert viewer["recording_complete"] is False
    assert len(warnings(stderr)) == 1, stderr
    expected = summarize(run_in_process(scenario))
    assert metrics(result) == pytest.approx(metrics(expected), rel=1e-12)


def test_run_with_a_viewer_that_cannot_record_still_writes_complete_results(tmp_path):
    out = tmp_path / "run"
    block_recording(out)
    cmd = [sys.executable, "-m", "ringmpc.orchestrator", "run", *FLAGS, "--viewer", "save"]
    proc = subprocess.run(
        [*cmd, "--out", str(out)], capture_output=True, text=True, timeout=120, cwd=ROOT
    )
    assert proc.returncode == 0, proc.stderr
    assert len(warnings(proc.stderr)) == 1, proc.stderr
    result = json.loads((out / "result.json").read_text())
    viewer = result["viewer"]
    assert viewer["status"] == "failed" and "Failed to create file" in viewer["reason"]
    assert viewer["recording_complete"] is False
    expected = run_in_process(small(6))
    from ringmpc.orchestrator.sim.results import summarize

    assert metrics(result) == pytest.approx(metrics(summarize(expected)), rel=1e-12)


def test_run_with_a_working_viewer_reports_a_complete_recording(tmp_path):
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "ringmpc.orchestrator", "run", *FLAGS, "--viewer", "save"]
    proc = subprocess.run(
        [*cmd, "--out", str(out)], capture_output=True, text=True, timeout=120, cwd=ROOT
    )
    assert proc.returncode == 0 and not warnings(proc.stderr), proc.stderr
    viewer = json.loads((out / "result.json").read_text())["viewer"]
    assert viewer == {
        "mode": "save",
        "status": "ok",
        "reason": None,
        "recording": str(out / "recording.rrd"),
        "steps_logged": 7,
        "recording_complete": True,
    }


def test_swarm_with_a_viewer_that_cannot_start_runs_to_the_end(tmp_path, capfd):
    out = tmp_path / "swarm"
    block_recording(out)
    scenario = small(6)
    result = run_swarm(scenario, out, SwarmOptions(observer_grace_s=2.0))
    try:
        err = capfd.readouterr().err
        assert_complete_without_the_viewer(result, scenario, 6, "status 1", err)
    finally:
        kill_all(processes_with(result["messaging"]["run_id"]))


def test_swarm_whose_viewer_is_killed_mid_run_runs_to_the_end(tmp_path, capfd):
    scenario = small(30)
    out = tmp_path / "swarm"
    swarm = Swarm(scenario, out, SwarmOptions())
    watcher = AtStep(swarm, 5, Role.VIEWER, lambda viewer: viewer.proc.send_signal(signal.SIGKILL))
    result = run_beside(swarm, watcher)
    assert watcher.acted_at is not None, "the viewer was never seen"
    assert_complete_without_the_viewer(result, scenario, 30, "signal 9", capfd.readouterr().err)
    assert not processes_with(swarm.run_id)


def test_a_swarm_that_fails_before_its_launch_leaves_no_viewer_server_child_or_secret(tmp_path):
    """Its viewer server (``--viewer serve``) is stopped with the children, and a secured run's
    passwords are deleted, whichever start-up step fails (here: the configs cannot be written)."""
    from ringmpc.messages.signals import StopFlag
    from tests.test_swarm import small

    out = tmp_path / "run"
    (out / "logs").mkdir(parents=True)
    (out / "nodes").write_text("a file where the configs' folder goes")
    swarm = Swarm(small("dmpc-is", steps=3), out, SwarmOptions(viewer="serve", secure=True))
    try:
        with StopFlag() as stop, pytest.raises(OSError):
            swarm.execute(stop)
        server = swarm.viewer.server
        assert server is not None and server.poll() is not None, "the viewer server is stopped"
        assert swarm.secured is not None and not Path(swarm.secured.dir).exists(), "deleted"
        assert not any(child.running for child in swarm.children)
    finally:  # whatever failed above, nothing of ours outlives the test
        swarm.close()
        swarm.viewer.stop()
