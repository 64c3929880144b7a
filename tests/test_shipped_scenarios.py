"""Every scenario file the project ships loads and runs: a short in-process run of each, and
the paper's file is exactly the defaults (Table 1)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ringmpc.orchestrator.scenario import Scenario, load_scenario
from ringmpc.orchestrator.sim.results import summarize
from ringmpc.orchestrator.sim.runner import run_in_process

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = sorted((ROOT / "scenarios").glob("*.toml"))


def test_the_project_ships_scenario_files():
    assert {p.name for p in SHIPPED} >= {"demo.toml", "paper.toml", "faults.toml"}


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_every_shipped_scenario_runs(path):
    scenario = load_scenario(path)
    f = scenario.faults
    scheduled = f.crashes or f.deorbits or f.link_cuts or f.partitions or f.router_restarts
    long_and_plain = scenario.run.steps > 100 and not scheduled
    steps = 3 if long_and_plain else scenario.run.steps  # a schedule is run as shipped
    output = run_in_process(scenario.replace("run", steps=steps))
    result = summarize(output)
    assert result["steps"] == steps
    assert np.isfinite(result["position_error_km"]["max"])
    assert np.isfinite(output.traces.eci_m).all()


def test_the_paper_file_is_table_1():
    assert load_scenario(ROOT / "scenarios" / "paper.toml") == Scenario()


def test_the_coop_file_is_the_paper_s_scenario_with_dmpc_coop_s_measured_settings():
    coop = load_scenario(ROOT / "scenarios" / "coop-p2.toml")
    assert coop == Scenario().replace(
        "controller", kind="dmpc-coop", tolerance=5e-5, coop_drift=0.6, coop_drift_filter=0.1
    )


def test_the_bursty_file_is_the_paper_s_scenario_under_bursts_as_the_link_study_flies_it():
    from ringmpc.orchestrator.experiments.links import LinkStudyParams, expand

    bursty = load_scenario(ROOT / "scenarios" / "bursty-links.toml")
    assert bursty == Scenario().replace(
        "controller", stale_plans="extrapolate", extrapolate_steps=10, trend_steps=16
    ).replace(
        "faults", link_drop=0.5, link_loss="gilbert-elliott", link_burst_steps=5.0,
        max_plan_age=30,
    )  # fmt: skip
    # the study's run of its remedy on scenario 0 at 50 % bursty loss: the same flight
    study = LinkStudyParams(variants=("dmpc-is+extrapolate10+trend16+age30",))
    run = next(s for s in expand(study) if s.name.endswith("-ge-d50-s0"))
    assert list(run.deorbited) == bursty.deorbited_ids()
    assert run.scenario() == bursty.replace("ring", deorbit_ids=list(run.deorbited))


def test_the_calibrated_file_changes_only_a_convention_the_paper_leaves_open():
    calibrated = load_scenario(ROOT / "scenarios" / "paper-calibrated.toml")
    assert calibrated == Scenario().replace("conventions", input_weight_unit="newton")
