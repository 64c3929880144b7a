"""`ringmpc run`: the output contract and the one-line errors for bad input."""

from __future__ import annotations

import json

import pytest

from ringmpc.orchestrator.sim.results import TRACE_COLUMNS, read_traces
from tests.cli_main import ringmpc_in_process as ringmpc
from tests.cli_main import ringmpc_process


def test_run_writes_the_result_contract_and_traces(tmp_path):
    out = tmp_path / "run"
    proc = ringmpc(
        "run", "--controller", "dmpc-is", "--neighbors", "2", "--sats", "8",
        "--deorbit-ids", "2,5", "--seed", "1", "--steps", "5", "--out", str(out),
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "position error" in proc.stdout
    result = json.loads((out / "result.json").read_text())
    for key in ("controller", "neighbors", "seed", "satellites", "deorbited", "steps",
                "position_error_km", "total_input", "delta_v_m_s", "optimization_time_s",
                "wall_time_s", "qp"):  # fmt: skip
        assert key in result
    assert result["deorbited"] == [2, 5] and result["satellites"] == 8
    assert set(result["position_error_km"]) >= {"mean", "max"}
    assert set(result["qp"]) >= {"solves", "median_ms", "p95_ms", "max_ms", "failures"}
    assert result["qp"]["solves"] == 6 * 5
    traces = read_traces(out / "traces.csv")
    assert tuple(traces) == TRACE_COLUMNS
    assert len(traces["step"]) == 6 * (5 + 1)
    assert sorted(set(traces["sat"])) == [0, 1, 3, 4, 6, 7]
    assert (traces["rounds"] == 0).all() and "coop" not in result, "DMPC-IS does not iterate"


def test_a_coop_run_reports_each_step_s_exchanges_and_residual(tmp_path):
    """With a tolerance, the satellites far from the gap stop after 3 exchanges in the first
    step (their residuals within it), the ones near it use all 10; traces.csv has both per
    satellite and step, result.json sums them up."""
    out = tmp_path / "run"
    proc = ringmpc(
        "run", "--controller", "dmpc-coop", "--tolerance", "1e-4", "--iterations", "10",
        "--sats", "16", "--deorbit-ids", "2", "--steps", "2", "--out", str(out),
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    result = json.loads((out / "result.json").read_text())
    traces = read_traces(out / "traces.csv")
    decided = (traces["step"] < 2) & (traces["sat"] != 2)
    rounds, residual = traces["rounds"][decided], traces["residual_rad"][decided]
    early = rounds < 10
    assert early.any() and (~early).any() and rounds.min() == 3
    assert (residual[early] <= 1e-4).all(), "stopped early only within the tolerance"
    assert (residual[~early] > 1e-4).any()
    coop = result["coop"]
    assert coop["iterations"] == 10 and coop["tolerance"] == 1e-4
    assert coop["rounds_per_step"]["mean"] == pytest.approx(rounds.mean(), rel=1e-12)
    assert coop["rounds_per_step"]["max"] == 10
    assert coop["stopped_early"] == pytest.approx(early.mean(), rel=1e-12)
    assert coop["residual_rad"]["max"] == pytest.approx(residual.max(), rel=1e-12)


def test_scenario_file_values_are_used_and_flags_override_them(tmp_path):
    scenario = tmp_path / "s.toml"
    scenario.write_text('[ring]\nsatellites = 10\ndeorbit = 3\n[controller]\nkind = "fd-mpc"\n')
    out = tmp_path / "run"
    proc = ringmpc("run", "--scenario", str(scenario), "--steps", "2", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    result = json.loads((out / "result.json").read_text())
    assert result["satellites"] == 10 and len(result["deorbited"]) == 3
    assert result["controller"] == "fd-mpc" and result["steps"] == 2


BAD_FLAGS = [
    (["--controller", "lqr"], "--controller"),
    (["--neighbors", "3"], "--neighbors"),
    (["--neighbors", "0"], "--neighbors"),
    (["--neighbors", "-2"], "--neighbors"),
    (["--sats", "10", "--deorbit", "10"], "--deorbit"),
    (["--sats", "10", "--deorbit", "12"], "--deorbit"),
    (["--deorbit-ids", "1,x"], "--deorbit-ids"),
    (["--deorbit-ids", "3,3"], "--deorbit-ids"),
    (["--deorbit-ids", "1,,2"], "--deorbit-ids"),
    (["--sats", "8", "--deorbit-ids", "1,9"], "--deorbit-ids"),
    (["--deorbit", "2", "--deorbit-ids", "1,2"], "--deorbit-ids"),
    (["--steps", "0"], "--steps"),
    (["--steps", "-3"], "--steps"),
    (["--steps", "ten"], "--steps"),
    (["--seed", "1.5"], "--seed"),
    (["--link-drop", "1.5"], "--link-drop"),
    (["--link-drop", "x"], "--link-drop"),
    (["--link-delay", "-1"], "--link-delay"),
]


@pytest.mark.parametrize(("flags", "named"), BAD_FLAGS)
def test_bad_flags_exit_2_with_one_line_naming_the_option(tmp_path, flags, named):
    out = tmp_path / "never"
    proc = ringmpc("run", *flags, "--out", str(out))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert named in lines[0] and "Traceback" not in proc.stderr
    assert not out.exists(), "nothing may be written on bad input"


BAD_SCENARIOS = [
    ("[ring]\nsatelites = 10\n", "ring.satelites"),
    ("[ring]\nsatellites = '10'\n", "ring.satellites"),
    ("[ring]\nsatellites = 10.5\n", "ring.satellites"),
    ("[controller]\nneighbors = 3\n", "controller.neighbors"),
    ("[controller]\nkind = 'pid'\n", "controller.kind"),
    ("[controller]\nalpha_u = -1.0\n", "controller.alpha_u"),
    ("[orbit]\naltitude_m = true\n", "orbit.altitude_m"),
    ("[ring]\ndeorbit_ids = [1, 'a']\n", "ring.deorbit_ids"),
    ("[ring]\ndeorbit_ids = [1, 1]\n", "ring.deorbit_ids"),
    ("[plant]\nmethod = 'Euler'\n", "plant.method"),
    ("[nonsense]\nx = 1\n", "nonsense"),
    ("[ring\n", "not valid TOML"),
]


@pytest.mark.parametrize(("text", "named"), BAD_SCENARIOS)
def test_bad_scenario_files_exit_2_naming_the_field(tmp_path, text, named):
    scenario = tmp_path / "bad.toml"
    scenario.write_text(text)
    out = tmp_path / "never"
    proc = ringmpc("run", "--scenario", str(scenario), "--out", str(out))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and named in lines[0], proc.stderr
    assert not out.exists()


def test_a_missing_scenario_file_is_a_clear_error(tmp_path):
    proc = ringmpc("run", "--scenario", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o"))
    assert proc.returncode == 2 and "--scenario" in proc.stderr


@pytest.mark.swarm
def test_the_entry_point_as_a_real_process_exits_2_with_one_line(tmp_path):
    out = tmp_path / "never"
    proc = ringmpc_process("run", "--neighbors", "3", "--out", str(out), timeout=120)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and "--neighbors" in proc.stderr
    assert not out.exists()
