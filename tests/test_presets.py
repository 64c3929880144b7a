"""Named presets (orchestrator/scenario/presets.py): each flies, equal to its settings
written out; a preset sets defaults only; bad names get one line."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ringmpc.orchestrator.scenario import Scenario, ScenarioError
from ringmpc.orchestrator.scenario.load import load_scenario, scenario_from_dict
from ringmpc.orchestrator.scenario.presets import PRESETS
from ringmpc.orchestrator.sim.results import summarize
from ringmpc.orchestrator.sim.runner import run_in_process
from tests.cli_main import ringmpc_in_process

SHORT = {"run": {"steps": 12}, "ring": {"satellites": 12, "deorbit_ids": [3, 7], "deorbit": 2}}


@pytest.mark.parametrize("name", list(PRESETS))
def test_a_preset_flies_as_its_settings_written_out(name):
    by_name = scenario_from_dict({"preset": name, **SHORT})
    written = Scenario().with_fields(
        PRESETS[name].fields
        | {f"{s}.{k}": v for s, table in SHORT.items() for k, v in table.items()}
    )
    assert by_name.to_dict() == written.to_dict()
    assert by_name.to_dict() != Scenario().with_fields({"run.steps": 12}).to_dict()
    a, b = run_in_process(by_name), run_in_process(written)
    np.testing.assert_array_equal(a.traces.accel_rtn_m_s2, b.traces.accel_rtn_m_s2)
    np.testing.assert_array_equal(a.traces.eci_m, b.traces.eci_m)
    assert summarize(a)["preset"] == name and "preset" not in summarize(b)


def test_a_preset_sets_defaults_only_the_file_and_the_flags_win(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('preset = "robust-links"\n[faults]\nmax_plan_age = 5\n')
    s = load_scenario(path)
    assert s.faults.max_plan_age == 5  # the file's own
    assert s.controller.stale_plans == "extrapolate" and s.controller.trend_steps == 16
    # --preset replaces the file's preset; a flag wins over both
    out = tmp_path / "run"
    proc = ringmpc_in_process(
        "run", "--scenario", str(path), "--preset", "physical-links", "--steps", "2",
        "--controller", "fd-mpc", "--viewer", "none", "--out", str(out),
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    result = json.loads((out / "result.json").read_text())
    assert result["preset"] == "physical-links" and result["controller"] == "fd-mpc"
    assert result["scenario"]["links"]["relays"] == "ring"
    assert result["scenario"]["controller"]["stale_plans"] == "hold"  # robust-links replaced
    assert result["scenario"]["faults"]["max_plan_age"] == 5


def test_an_unknown_preset_is_one_line_naming_the_allowed(tmp_path):
    with pytest.raises(ScenarioError, match="^preset: must be one of robust-links, coop-p2"):
        scenario_from_dict({"preset": "fast"})
    path = tmp_path / "s.toml"
    path.write_text('preset = "fast"\n')
    proc = ringmpc_in_process("run", "--scenario", str(path), "--dry-run")
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert "preset: must be one of" in proc.stderr


def test_ringmpc_presets_lists_each_with_its_study():
    proc = ringmpc_in_process("presets")
    assert proc.returncode == 0
    for name, preset in PRESETS.items():
        assert f"{name}: " in proc.stdout and preset.study in proc.stdout
        for dotted in preset.fields:
            assert dotted in proc.stdout


def test_the_python_api_takes_a_preset_as_the_flag_does(tmp_path):
    from ringmpc.api import scenario_of

    flags = {"sats": 12, "steps": 12, "deorbit_ids": [3, 7]}
    by_keyword = scenario_of(None, None, {"preset": "robust-links", **flags})
    assert by_keyword.to_dict() == scenario_from_dict({"preset": "robust-links", **SHORT}).to_dict()
    assert by_keyword.preset == "robust-links"
    path = tmp_path / "s.toml"
    path.write_text('preset = "coop-p2"\n[faults]\nmax_plan_age = 5\n')
    replaced = scenario_of(path, None, {"preset": "robust-links"})  # replaces the file's
    assert replaced.preset == "robust-links" and replaced.faults.max_plan_age == 5
    with pytest.raises(ScenarioError, match="^preset: must be one of robust-links"):
        scenario_of(None, None, {"preset": "fastest"})
    with pytest.raises(ScenarioError, match="^preset: give it with a scenario file or none"):
        scenario_of(Scenario(), None, {"preset": "robust-links"})
