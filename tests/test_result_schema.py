"""result.json's schema and reference (orchestrator/sim/result_schema.py): shipped as
generated, a valid JSON Schema, and met by the runs of every kind in process (the swarm's,
partial and failed ones: tests/test_supervision.py and tests/test_fault_campaign.py)."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import jsonschema
import pytest

import ringmpc
from ringmpc.orchestrator.experiments.sweep import checked_result
from ringmpc.orchestrator.sim import result_schema
from ringmpc.orchestrator.sim.results import TRACE_COLUMNS, read_traces
from tests.result_check import VALIDATOR, valid_result

DOCS = Path(__file__).resolve().parents[1] / "docs"


def test_the_shipped_schema_and_reference_are_the_generated_ones():
    assert (DOCS / "result.schema.json").read_text() == result_schema.schema_text()
    assert (DOCS / "RESULTS.md").read_text() == result_schema.reference_markdown()
    jsonschema.Draft202012Validator.check_schema(result_schema.result_schema())


def test_every_traces_column_is_described_with_its_unit():
    assert tuple(result_schema.TRACE_FIELDS) == TRACE_COLUMNS
    for name, (unit, _) in result_schema.TRACE_FIELDS.items():
        suffix = {"m": "_m", "s": "_s", "rad": "_rad", "m/s": "_m_s", "rad/s": "_rad_s",
                  "m/s^2": "_m_s2", "ms": "_ms"}.get(unit)  # fmt: skip
        assert suffix is None or name.endswith(suffix), (name, unit)


RUNS = {
    "dmpc-is": dict(controller="dmpc-is", sats=12, deorbit_ids=[3], steps=12),
    "centmpc": dict(controller="centmpc", sats=10, deorbit_ids=[2], steps=6),
    # geometric links, relays and dmpc-coop's exchanges: the links and coop sections
    "coop-links": dict(
        controller="dmpc-coop", sats=12, deorbit_ids=[3], steps=8, preset="physical-links"
    ),
    # a deorbit mid-run and a lossy link
    "mid-run": dict(
        controller="fd-mpc",
        sats=12,
        deorbit_ids=[3],
        steps=12,
        fields={"faults.deorbits": [[5, 6]], "faults.link_drop": 0.3},
    ),  # fmt: skip
    # a Walker shell under J2 and drag, told the mean states: shell, station_keeping and
    # mean_elements
    "shell-j2-drag": dict(
        controller="dmpc-is",
        sats=12,
        deorbit_ids=[3],
        steps=8,
        fields={
            "shell.planes": 2,
            "orbit.inclination_deg": 53.0,
            "plant.forces": ["two-body", "j2", "drag"],
        },
    ),  # fmt: skip
}


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    out = {}
    for name, kwargs in RUNS.items():
        kwargs = copy.deepcopy(kwargs)
        out[name] = ringmpc.run(out=tmp_path_factory.mktemp(name) / "run", **kwargs)
    return out


@pytest.mark.parametrize("name", list(RUNS))
def test_each_kind_of_run_writes_a_result_the_schema_accepts(flown, name):
    result = valid_result(flown[name].run_dir)
    sections = {"coop-links": ("coop", "links"), "shell-j2-drag": ("shell", "station_keeping",
                "mean_elements")}.get(name, ())  # fmt: skip
    for section in sections:
        assert section in result, section  # the optional sections are checked when there
    assert result["result_version"] == result_schema.RESULT_VERSION
    columns = read_traces(flown[name].run_dir / "traces.csv")
    assert tuple(columns) == TRACE_COLUMNS


def test_an_undescribed_field_or_a_wrong_type_is_refused(flown):
    result = json.loads((flown["dmpc-is"].run_dir / "result.json").read_text())
    assert not list(VALIDATOR.iter_errors(result))
    extra = result | {"something_new": 1}
    assert any("something_new" in e.message for e in VALIDATOR.iter_errors(extra))
    wrong = copy.deepcopy(result)
    wrong["position_error_km"]["mean"] = "small"
    assert list(VALIDATOR.iter_errors(wrong))
    unknown_qp = copy.deepcopy(result)
    unknown_qp["qp"]["median_ms"] = None  # a partial run's: allowed
    assert not list(VALIDATOR.iter_errors(unknown_qp))


def test_a_result_of_another_layout_or_a_foreign_file_is_damaged_for_a_resume(flown, tmp_path):
    from ringmpc.orchestrator.experiments.sweep import RunSpec

    whole = json.loads((flown["dmpc-is"].run_dir / "result.json").read_text())
    spec = RunSpec(scenario_index=0, seed=whole["seed"], controller="dmpc-is",
                   neighbors=whole["neighbors"], satellites=whole["satellites"],
                   deorbited=tuple(whole["deorbited"]), steps=whole["steps"])  # fmt: skip
    cases = {
        "older": (whole | {"result_version": 0}, "result.json is layout 0, this ringmpc writes 1"),
        "none": (
            {k: v for k, v in whole.items() if k != "result_version"},
            "result.json is layout None, this ringmpc writes 1",
        ),  # fmt: skip
        "foreign": (["not", "a", "result"], "result.json is not a table"),
        "another run's": (
            whole | {"seed": whole["seed"] + 1},
            "result.json is another run's (its controller, p or seed differ)",
        ),
    }
    for name, (content, why) in cases.items():
        (tmp_path / name).mkdir()
        (tmp_path / name / "result.json").write_text(json.dumps(content))
        assert checked_result(tmp_path / name, spec) == (None, why), name
    (tmp_path / "whole").mkdir()
    (tmp_path / "whole" / "result.json").write_text(json.dumps(whole))
    assert checked_result(tmp_path / "whole", spec) == (whole, None)
