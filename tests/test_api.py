"""The Python API (ringmpc/api.py): the same runs as the command line's, settings as the
flags' keywords or dotted fields, a Result to read back, a finished run loaded again."""

from __future__ import annotations

import numpy as np
import pytest

import ringmpc
from ringmpc.orchestrator.scenario import Scenario, ScenarioError
from ringmpc.orchestrator.sim.results import summarize
from ringmpc.orchestrator.sim.runner import run_in_process

SMALL = {"sats": 12, "deorbit_ids": [3, 4], "steps": 20}


def test_run_flies_what_the_keywords_say_and_equals_the_runner(tmp_path):
    result = ringmpc.run(controller="fd-mpc", neighbors=4, out=tmp_path / "r", **SMALL)
    s = result.scenario
    assert (s.controller.kind, s.controller.neighbors, s.ring.satellites) == ("fd-mpc", 4, 12)
    assert s.ring.deorbit == 2, "deorbit_ids sets the count as the flag does"
    expected = summarize(run_in_process(s))
    for key in ("position_error_km", "total_input", "delta_v_m_s", "position_error_history_km"):
        assert result.metrics[key] == expected[key], key
    traces = result.traces()
    commanded = traces["step"] < 20  # the last row of each satellite: its final state alone
    assert np.isfinite(traces["a_t_m_s2"][commanded]).all() and len(set(traces["sat"])) == 10
    assert result.position_error_km["mean"] > 0 and result.total_input > 0
    again = ringmpc.load(tmp_path / "r")
    assert again.scenario == s and again.metrics == result.metrics


def test_fields_by_dotted_name_and_a_scenario_file(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text("[ring]\nsatellites = 12\ndeorbit_ids = [3, 4]\n[run]\nsteps = 5\n")
    result = ringmpc.run(path, fields={"faults.link_drop": 0.2}, out=tmp_path / "r")
    assert result.scenario.faults.link_drop == 0.2 and result.scenario.run.steps == 5
    assert result.scenario == Scenario().with_fields({
        "ring.satellites": 12, "ring.deorbit_ids": [3, 4], "run.steps": 5,
        "faults.link_drop": 0.2,
    })  # fmt: skip


def test_bad_settings_are_named():
    with pytest.raises(ScenarioError, match=r"^sats \(ring.satellites\): must lie in 3\.\.5000"):
        ringmpc.run(sats=1)
    with pytest.raises(TypeError, match="unknown setting 'bogus'"):
        ringmpc.run(bogus=1)
    with pytest.raises(ScenarioError, match="no readable result.json"):
        ringmpc.load("/nonexistent")


def test_the_traces_as_a_dataframe(tmp_path):
    result = ringmpc.run(out=tmp_path / "r", **SMALL)
    frame = result.dataframe()
    assert len(frame) == 21 * 10 and {"sat", "step", "a_t_m_s2"} <= set(frame.columns)


@pytest.mark.swarm
def test_swarm_equals_run_and_a_sweep_beside_centmpc(tmp_path):
    flown = ringmpc.swarm(controller="spacing-law", out=tmp_path / "s", **SMALL)
    assert flown.metrics["messaging"]["status"] == "complete"
    alone = ringmpc.run(flown.scenario, out=tmp_path / "r")
    assert flown.metrics["position_error_km"] == alone.metrics["position_error_km"]
    both = ["centmpc", "spacing-law"]
    swept = ringmpc.sweep(out=tmp_path / "w", controllers=both, neighbors=[2], scenarios=2,
                          satellites=12, deorbit=2, steps=5)  # fmt: skip
    assert sorted({r["controller"] for r in swept.rows}) == ["centmpc", "spacing-law"]
    assert len(swept.rows) == 4
