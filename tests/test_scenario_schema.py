"""The scenario declared once (orchestrator/scenario/): the schema makes the flags, the checks,
the editor's JSON Schema and the reference page, and a run takes the bundle built from it
once. The JSON Schema is checked by an independent validator (jsonschema) against the
shipped scenario files."""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import tomllib
from pathlib import Path

import jsonschema
import pytest

from ringmpc.messages.options import item_type
from ringmpc.orchestrator.cli.main import build_parser
from ringmpc.orchestrator.scenario import (
    Scenario,
    ScenarioError,
    as_built,
    build,
    scenario_from_dict,
)
from ringmpc.orchestrator.scenario.checks import DECLARED
from ringmpc.orchestrator.scenario.flags import flagged
from ringmpc.orchestrator.scenario.json_schema import scenario_json_schema, schema_text
from ringmpc.orchestrator.scenario.reference import reference_markdown
from ringmpc.orchestrator.sim.runner import run_in_process
from tests.cli_main import ringmpc_in_process as ringmpc

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "orchestrator" / "scenario"
SHIPPED = sorted((ROOT / "scenarios").glob("*.toml"))
RANGED = [d for d in DECLARED if d.option.low is not None]


def test_every_field_is_declared_with_its_help_and_its_default_passes_its_own_checks():
    assert len(DECLARED) > 60
    for d in DECLARED:
        assert d.option.help, d.dotted
        values = d.default if isinstance(d.default, list) else [d.default]
        for v in values:
            assert not d.option.choices or v in d.option.choices, d.dotted
            assert d.option.low is None or d.option.low <= v <= d.option.high, d.dotted
    assert Scenario() == scenario_from_dict({})


def test_flags_are_unique_and_each_is_in_the_parser_of_its_commands():
    flags = [d.option.flag for d in DECLARED if d.option.flag]
    assert len(flags) == len(set(flags))
    sub = build_parser()._subparsers._group_actions[0].choices
    for command in ("run", "swarm"):
        options = {s for a in sub[command]._actions for s in a.option_strings}
        assert {d.option.flag for d in flagged(command)} <= options
    assert "--router-restart" in {s for a in sub["swarm"]._actions for s in a.option_strings}
    assert "--router-restart" not in {s for a in sub["run"]._actions for s in a.option_strings}


def _flag_value(d):
    """A value each flag accepts (as typed) and what the field then holds."""
    o = d.option
    if o.flag == "--sats":  # its low (3) leaves too few for the default 5 deorbited
        return "12", 12
    if o.flag == "--guidance":  # mean needs an inclined orbit under zonal terms (a rule)
        return "osculating", "osculating"
    if o.flag == "--tle-file":  # a real file of TLEs, one per satellite of the default ring
        import tempfile

        from tests.test_tle import ring_tles

        path = Path(tempfile.mkdtemp(prefix="ringmpc-tle-")) / "ring.tle"
        path.write_text(ring_tles(n=40))
        return str(path), str(path)
    if d.name == "feedforward":  # a list of forces the plant must have: the default has none
        return "off", []
    if o.choices:
        return o.choices[-1], o.choices[-1]
    if d.name == "deorbit_ids":
        return "1,2", [1, 2]
    if o.repeat:
        examples = {
            "--link-cut": ("0,1,2,3", [0, 1, 2, 3]), "--partition": ("1,2,3,4", [1, 2, 3, 4]),
            "--crash": ("0@3:5", [0, 3, 5]), "--deorbit-at": ("1@4", [1, 4]),
            "--router-restart": ("2", 2), "--drop-window": ("3,9,0.25", [3.0, 9.0, 0.25]),
            "--host-down": ("1,5,9", [1, 5, 9]), "--host-unplug": ("1@4", [1, 4]),
            "--host-router-restart": ("2@6", [2, 6]),
            "--host-delay": ("1,5,9,20", [1.0, 5.0, 9.0, 20.0]),
        }  # fmt: skip
        text, value = examples[o.flag]
        return text, [value]
    low = o.low if item_type(d.type) is int else float(o.low)
    return str(low), low


@pytest.mark.parametrize("d", [d for d in DECLARED if d.option.flag], ids=lambda d: d.option.flag)
def test_each_flag_sets_its_field(d):
    text, value = _flag_value(d)
    args = build_parser().parse_args(["swarm", d.option.flag, text])
    from ringmpc.orchestrator.scenario.flags import scenario_from_args

    scenario = scenario_from_args(args)
    assert getattr(getattr(scenario, d.section), d.name) == value


@pytest.mark.parametrize("d", RANGED, ids=lambda d: d.dotted)
def test_a_value_just_outside_a_declared_range_is_refused_naming_the_field(d):
    integral = item_type(d.type) is int
    for bad in (d.option.low - (1 if integral else max(abs(d.option.low) * 1e-6, 1e-300)),
                d.option.high + (1 if integral else abs(d.option.high) * 1e-6)):  # fmt: skip
        value = [bad] if isinstance(d.default, list) else bad
        with pytest.raises(ScenarioError, match=rf"^{d.section}\.{d.name}: must lie in"):
            scenario_from_dict({d.section: {d.name: value}})


def test_a_wrong_type_and_an_unknown_field_are_refused_naming_them():
    with pytest.raises(ScenarioError, match=r"^ring\.satellites: expected int, got 'forty'"):
        scenario_from_dict({"ring": {"satellites": "forty"}})
    with pytest.raises(ScenarioError, match=r"^controller\.kindd: unknown field"):
        scenario_from_dict({"controller": {"kindd": "dmpc-is"}})
    with pytest.raises(ScenarioError, match=r"^faults\.link_cuts\[0\]\[1\]: expected int"):
        scenario_from_dict({"faults": {"link_cuts": [[0, 1.5, 2, 3]]}})
    with pytest.raises(ScenarioError, match=r"^controller\.kinds: no such scenario field"):
        Scenario().with_fields({"controller.kinds": "fd-mpc"})


def test_the_shipped_json_schema_and_reference_page_are_the_generated_ones():
    assert (ROOT / "scenarios" / "scenario.schema.json").read_text() == schema_text(False)
    assert (ROOT / "docs" / "SCENARIO.md").read_text() == reference_markdown(False)
    page = reference_markdown(False)
    for d in DECLARED:
        assert f"`{d.name}`" in page and f"## [{d.section}]" in page
        assert d.option.flag is None or f"`{d.option.flag}`" in page


def test_ringmpc_schema_prints_the_shipped_schema_and_page():
    proc = ringmpc("schema", "--builtin")
    assert proc.returncode == 0 and proc.stdout == schema_text(False)
    assert ringmpc("schema", "--markdown", "--builtin").stdout == reference_markdown(False)
    # without --builtin: the installed plugins' options too (examples/spacing-law's)
    installed = json.loads(ringmpc("schema").stdout)["properties"]
    assert (
        "--spacing-law-settle-orbits"
        in installed["spacing-law"]["properties"]["settle_orbits"]["description"]
    )
    assert (
        "## [spacing-law] (a plugin controller's options)" in ringmpc("schema", "--markdown").stdout
    )


def test_the_json_schema_accepts_every_shipped_scenario_and_rejects_planted_errors():
    schema = scenario_json_schema(installed=False)
    jsonschema.Draft202012Validator.check_schema(schema)
    validator = jsonschema.Draft202012Validator(schema)
    for path in SHIPPED:
        data = tomllib.loads(path.read_text())
        assert list(validator.iter_errors(data)) == [], path.name
        scenario_from_dict(data)  # and the loader agrees
    planted = [
        {"ring": {"satellites": "forty"}},  # a wrong type
        {"conventions": {"input_weight_unit": "furlong"}},  # not an allowed value
        {"faults": {"link_drop": 1.5}},  # out of range
        {"plant": {"forces": ["two-body", "warp"]}},  # a list item not allowed
        {"run": {"stepz": 3}},  # an unknown field
        {"runs": {}},  # an unknown section
    ]
    for data in planted:
        assert list(validator.iter_errors(data)), data
        with pytest.raises(ScenarioError):
            scenario_from_dict(data)
    # a controller's name: the built-ins are the editor's examples, a plugin's is allowed too;
    # the loader asks the registry
    with pytest.raises(ScenarioError, match="controller.kind: must be one of centmpc, "):
        scenario_from_dict({"controller": {"kind": "dmpc-xx"}})


def _entries_into_the_package(call) -> list[str]:
    """The functions of orchestrator/scenario/ called from outside it while ``call`` runs."""
    entries: list[str] = []
    # the package's files, by the checkout's path or the ringmpc/ links' (how it is imported)
    inside = (str(PACKAGE), str(ROOT / "ringmpc" / "orchestrator" / "scenario"))

    def profile(frame, event, arg):
        if event != "call" or not frame.f_code.co_filename.startswith(inside):
            return
        caller = frame.f_back
        if caller is None or not caller.f_code.co_filename.startswith(inside):
            entries.append(frame.f_code.co_name)

    sys.setprofile(profile)
    try:
        call()
    finally:
        sys.setprofile(None)
    return entries


def test_a_run_enters_the_scenario_package_once():
    scenario = Scenario().replace("ring", satellites=8, deorbit=1).replace("run", steps=3)
    assert _entries_into_the_package(lambda: run_in_process(scenario)) == ["as_built"]
    built = build(scenario)
    assert _entries_into_the_package(lambda: run_in_process(built)) == ["as_built"]
    coop = scenario.replace("controller", kind="dmpc-coop")
    assert _entries_into_the_package(lambda: run_in_process(coop)) == ["as_built"]


def test_a_swarm_takes_the_same_bundle_and_enters_once(tmp_path):
    from ringmpc.orchestrator.swarm.nodes import SwarmOptions
    from ringmpc.orchestrator.swarm.supervisor import Swarm

    scenario = Scenario().replace("ring", satellites=8, deorbit=1).replace("run", steps=3)

    def configure():
        swarm = Swarm(scenario, tmp_path, SwarmOptions(viewer="none"))
        swarm.nodes.write_configs()
        return swarm

    assert _entries_into_the_package(configure) == ["as_built"]
    written = json.loads((tmp_path / "nodes" / "agent.json").read_text())
    built = as_built(scenario)
    assert written["params"] == dataclasses.asdict(built.params)
    assert written["plans"] == dataclasses.asdict(built.agent.plans)
    plant = json.loads((tmp_path / "nodes" / "plant.json").read_text())
    assert plant["world"]["survivors"] == list(built.survivors)


def test_the_consumers_settings_are_filled_by_name_from_the_scenario():
    s = Scenario().with_fields({
        "controller.stale_plans": "extrapolate", "controller.trend_steps": 9,
        "controller.extrapolate_steps": 4, "faults.max_plan_age": 7,
        "controller.coop_drift": 0.25, "controller.iterations": 3,
    })  # fmt: skip
    agent = build(s).agent
    assert dataclasses.asdict(agent.plans) == {
        "max_plan_age": 7, "stale_plans": "extrapolate", "extrapolate_steps": 4, "trend_steps": 9
    }  # fmt: skip
    assert agent.coop.coop_drift == 0.25 and agent.coop.iterations == 3
    for name in ("trend_steps", "coop_drift"):  # one spelling, the schema's
        assert name in {d.name for d in DECLARED}


def test_the_build_derives_the_paper_s_physics():
    built = build(Scenario())
    assert built.reference.radius_m == 6378137.0 + 500e3
    n = math.sqrt(3.986004418e14 / built.reference.radius_m**3)
    assert built.params.mean_motion_rad_s == pytest.approx(n, rel=1e-15)
    assert built.params.u_max_m_s2 == pytest.approx(0.2 / 200.0)
    assert len(built.survivors) == 35 and set(built.deorbited).isdisjoint(built.survivors)
    assert built.world.per_side == 1 and built.central.neighbors == 2
