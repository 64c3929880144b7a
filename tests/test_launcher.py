"""Nodes forked from the warm server behave as the processes they replace (`python -m ...`):
their own argv, environment, log, session and title; Popen's exit statuses; a server that
imported the heavy modules once (orchestrator/swarm/launcher.py)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ringmpc.agents.qp import scaled_model
from ringmpc.orchestrator.scenario import Scenario, build
from ringmpc.orchestrator.swarm.launcher import WARM_PARAMS_ENV, ForkedProcess, _as_json, start_node
from ringmpc.orchestrator.swarm.warm import build_swarm_model, handed_over, swarm_of

PROBE = ["-m", "tests.forked_probe"]
ROOT = Path(__file__).resolve().parents[1]


def lines(log: Path) -> dict[str, str]:
    return dict(line.partition(" ")[::2] for line in log.read_text().splitlines())


def wait_for_output(log: Path, timeout_s: float = 30.0) -> None:
    until = time.monotonic() + timeout_s
    while time.monotonic() < until:
        if log.exists() and "preloaded-numpy" in log.read_text():
            return
        time.sleep(0.02)
    raise AssertionError(f"no output in {log} within {timeout_s} s")


@pytest.mark.swarm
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


@pytest.mark.swarm
def test_a_forked_node_finds_its_first_steps_done_by_the_server(tmp_path):
    """BLAS limited, the agent's parser built, the configs' field types resolved: warm_nodes."""
    log = tmp_path / "probe.log"
    assert ForkedProcess([*PROBE, "exit", "0"], {}, log).wait(30) == 0
    seen = lines(log)
    assert seen["warm-blas"] == "True" and seen["warm-parser"] == "True", seen
    # AgentNodeConfig with its MpcParams and CoopSettings, CentralNodeConfig, PlantNodeConfig
    # with its WorldSpec
    assert int(seen["warm-types"]) >= 6, seen


@pytest.mark.swarm
def test_a_forked_node_has_the_environment_it_is_given_and_not_ours(tmp_path, monkeypatch):
    monkeypatch.setenv("PROBE", "the orchestrator's")
    log = tmp_path / "probe.log"
    assert ForkedProcess([*PROBE, "exit", "0"], {}, log).wait(30) == 0
    assert lines(log)["probe-env"] == "<unset>"


@pytest.mark.swarm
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


@pytest.mark.swarm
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


def test_the_server_builds_the_model_of_the_swarm_it_is_given():
    params = build(Scenario().replace("controller", horizon=17, alpha_u=3e-3)).params
    built = scaled_model.cache_info().misses
    sent, kind = swarm_of(_as_json(params, "fd-mpc"))
    assert (sent, kind) == (params, "fd-mpc"), "the launcher's JSON brings both back equal"
    build_swarm_model(sent)
    assert scaled_model.cache_info().misses == built + 1, "built once, as JSON brought it"
    model = scaled_model(params)
    assert scaled_model.cache_info().misses == built + 1, "then found, not built again"
    assert model.params == params and model.params.horizon == 17
    assert swarm_of("") == (None, None) and swarm_of(None) == (None, None)
    build_swarm_model(None)
    assert scaled_model.cache_info().misses == built + 1


@pytest.mark.swarm
def test_a_fresh_swarm_s_agents_inherit_their_model_from_the_server(tmp_path):
    """A new orchestrator starts the server with its swarm's controller parameters (not the
    default's: a horizon of its own here): no forked agent builds its model."""
    scenario = tmp_path / "short-horizon.toml"
    scenario.write_text("[controller]\nhorizon = 20\n")
    out = tmp_path / "run"
    env = {k: v for k, v in os.environ.items() if k != WARM_PARAMS_ENV}
    proc = subprocess.run(
        [sys.executable, "-m", "ringmpc.orchestrator", "swarm", "--scenario", str(scenario),
         "--sats", "6", "--deorbit", "1", "--steps", "3", "--viewer", "none", "--out", str(out)],
        capture_output=True, text=True, timeout=180, cwd=ROOT, env=env,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    messaging = json.loads((out / "result.json").read_text())["messaging"]
    agents = {name: c for name, c in messaging["nodes"].items() if name.startswith("agent")}
    assert len(agents) == 5
    # `ringmpc swarm` started the server before its own imports and handed it the parameters
    assert all(c["model_built"] == 0 for c in agents.values()), agents
    assert all(0 < c["controller_setup_s"] < 5 for c in agents.values()), agents
    assert messaging["startup_from_command_s"] > messaging["startup_s"] > 0


@pytest.mark.swarm
def test_the_handed_over_parameters_are_read_once_written_and_not_waited_for_forever(tmp_path):
    path = tmp_path / "params.json"
    me = os.getpid()
    assert handed_over(None, me) is None and handed_over("", me) is None
    assert handed_over(str(path), me, wait_s=0.05) is None, "nothing written: it stops waiting"
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)  # fmt: skip
    assert handed_over(str(path), int(gone.stdout), wait_s=60) is None, "nor for a dead command"
    path.write_text('{"horizon": 20}')
    assert handed_over(str(path), me, wait_s=0.05) == '{"horizon": 20}'


def _early_servers() -> set[int]:
    """Processes whose environment names a hand-over file (servers started early)."""
    found = set()
    for proc in Path("/proc").iterdir():
        try:
            if (
                proc.name.isdigit()
                and b"RINGMPC_WARM_PARAMS_FILE=" in (proc / "environ").read_bytes()
            ):
                found.add(int(proc.name))
        except OSError:
            pass
    return found


@pytest.mark.swarm
def test_a_swarm_command_refused_for_bad_input_leaves_no_server_behind(tmp_path):
    before = _early_servers()
    proc = subprocess.run(
        [sys.executable, "-m", "ringmpc.orchestrator", "swarm", "--sats", "-3",
         "--out", str(tmp_path / "x")],
        capture_output=True, text=True, timeout=120, cwd=ROOT,
    )  # fmt: skip
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "--sats" in proc.stderr
    until = time.monotonic() + 30
    while _early_servers() - before and time.monotonic() < until:
        time.sleep(0.1)
    assert not _early_servers() - before, "the server started early stopped by itself"
    assert not (tmp_path / "x").exists()


LAUNCH_PATH = """
import sys
from pathlib import Path
from ringmpc.orchestrator.cli.main import build_parser, scenario_from_args
from ringmpc.orchestrator.swarm.supervisor import Swarm, SwarmOptions
# the viewer's modules, exec'ed cold
import ringmpc.orchestrator.cli.progress, ringmpc.orchestrator.viewer.node
for kind in ("centmpc", "dmpc-is", "dmpc-coop"):
    args = build_parser().parse_args(["swarm", "--controller", kind])
    swarm = Swarm(scenario_from_args(args), Path(sys.argv[1]) / kind, SwarmOptions())
    swarm.nodes.write_configs()
SOLVERS = {"scipy", "clarabel", "matplotlib"}
print(sorted({name.split(".")[0] for name in sys.modules} & SOLVERS))
# what writes the result once the nodes are gone (supervisor.run_swarm), named on its own
import ringmpc.orchestrator.sim.results, ringmpc.orchestrator.swarm.result, ringmpc.plant.trace_file
print(sorted({name.split(".")[0] for name in sys.modules} & SOLVERS))
"""


@pytest.mark.swarm
def test_the_command_launches_writes_its_result_and_the_viewer_starts_without_a_solver(tmp_path):
    """`ringmpc swarm` parses, validates and writes every node's config with numpy alone, so
    its launch does not wait for scipy and Clarabel (the server loads them meanwhile); the
    viewer, exec'ed at the launch, neither (docs/PERFORMANCE.md, "Start-up"); nor what writes
    the result once the nodes are gone ("The command's end")."""
    proc = subprocess.run(
        [sys.executable, "-c", LAUNCH_PATH, str(tmp_path)],
        capture_output=True, text=True, timeout=120, cwd=ROOT, check=True,
    )  # fmt: skip
    assert proc.stdout.split() == ["[]", "[]"], proc.stdout
    for kind in ("centmpc", "dmpc-is", "dmpc-coop"):  # the plant's and the controllers' configs
        assert len(list((tmp_path / kind).rglob("*.json"))) >= 2, kind


@pytest.mark.swarm
def test_a_node_that_cannot_be_preloaded_is_execed_and_the_others_forked(tmp_path):
    """The viewer's Rerun starts threads at import (launcher.COLD_MODULES): exec'ed, as
    `python -m`, with the log and the exit status a forked node has."""
    log = tmp_path / "viewer.log"
    cold = start_node(["-m", "ringmpc.orchestrator.viewer.node", "--help"], dict(os.environ), log)
    assert isinstance(cold, subprocess.Popen) and cold.wait(60) == 0
    assert "usage: python -m ringmpc.orchestrator.viewer.node" in log.read_text()
    forked = start_node([*PROBE, "exit", "4"], {}, tmp_path / "probe.log")
    assert isinstance(forked, ForkedProcess) and forked.wait(30) == 4
    with pytest.raises(ValueError, match="-m"):
        start_node(["orchestrator/viewer/node.py"], {}, tmp_path / "x.log")
