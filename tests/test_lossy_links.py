"""Lossy links (docs/LINKS.md): the time-aligned use of late plans, Gilbert-Elliott bursts,
their options and errors, the closed loop under loss, run == swarm, and the link study."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from ringmpc.agents.model import THETA
from ringmpc.agents.plans import PlanMemory, PlanSettings, extrapolate_plan, shift_plan
from ringmpc.messages.links import LinkFaults, _chain_block, gilbert_elliott_rates
from ringmpc.messages.typed import from_jsonable, to_jsonable
from ringmpc.orchestrator.experiments.links import (
    LinkStudyParams,
    collect,
    expand,
    load_params,
    run_study,
    write_links_report,
)
from ringmpc.orchestrator.experiments.sweep import SweepError
from ringmpc.orchestrator.scenario import Scenario, ScenarioError, load_scenario
from ringmpc.orchestrator.sim.results import summarize
from ringmpc.orchestrator.sim.runner import run_in_process
from ringmpc.plant.trace_file import load_traces
from tests.cli_main import ringmpc_in_process as ringmpc
from tests.test_bad_input import assert_refused

HORIZON = 5


def plan_with_terminal(terminal_rad: float, step: int) -> np.ndarray:
    """A plan whose every state is distinct (so a shift shows) and whose last angle is set."""
    states = np.arange(HORIZON * 6, dtype=float).reshape(HORIZON, 6) + 100.0 * step
    states[-1, THETA] = terminal_rad
    return states


# Plan memory ------------------------------------------------------------------------------


def test_without_a_fault_extrapolate_uses_the_fresh_plan_as_hold_does():
    hold, ext = (
        PlanMemory(PlanSettings(max_plan_age=3)),
        PlanMemory(PlanSettings(max_plan_age=3, stale_plans="extrapolate")),
    )
    for s, terminal in enumerate((0.1, 0.3, 0.2, 0.6)):
        for memory in (hold, ext):
            memory.receive(4, s, plan_with_terminal(terminal, s))
        got_hold, _ = hold.usable(s + 1, [4])
        got_ext, stale = ext.usable(s + 1, [4])
        np.testing.assert_array_equal(got_ext[4], got_hold[4])
        np.testing.assert_array_equal(got_ext[4], plan_with_terminal(terminal, s))
        assert stale == set()


def test_a_late_plan_moves_on_at_the_terminal_trend_over_two_steps_or_more():
    memory = PlanMemory(PlanSettings(max_plan_age=5, stale_plans="extrapolate"))
    # Terminals 0.10 (step 2), 0.17 (step 4), 0.16 (step 5): the trend up to step 5 is taken
    # against the newest plan at least two steps before it (step 4 is only one step back).
    for s, terminal in ((2, 0.10), (4, 0.17), (5, 0.16)):
        memory.receive(8, s, plan_with_terminal(terminal, s))
    trend = (0.16 - 0.10) / 3
    assert memory.trend(8, 5) == pytest.approx(trend, rel=1e-12)
    plans, stale = memory.usable(9, [8])  # made at 5, used at 9: three steps late
    assert stale == {8}
    expected = shift_plan(plan_with_terminal(0.16, 5), 3)
    expected[-3:, THETA] += trend * np.arange(1, 4)
    np.testing.assert_allclose(plans[8], expected, rtol=0, atol=1e-15)
    assert plans[8][-1, THETA] == pytest.approx(0.16 + 3 * trend)
    # Only the held angles move: every other column is shift and hold's.
    held = shift_plan(plan_with_terminal(0.16, 5), 3)
    np.testing.assert_array_equal(np.delete(plans[8], THETA, axis=1), np.delete(held, THETA, 1))


def test_a_longer_trend_baseline_takes_the_newest_plan_that_far_back():
    """trend_steps = 5: the baseline is the newest plan at least 5 steps before the last
    one received, so a zigzag that a 2-step trend would follow is averaged over 5 or more."""
    memory = PlanMemory(PlanSettings(max_plan_age=30, stale_plans="extrapolate", trend_steps=5))
    two = PlanMemory(
        PlanSettings(max_plan_age=30, stale_plans="extrapolate")
    )  # the default, for comparison
    zigzag = {s: 0.01 * s + (2e-3 if s % 2 else 0.0) for s in range(12)}
    for s in (0, 1, 2, 3, 5, 6, 8, 9, 10):  # 4, 7 and 11 lost
        for m in (memory, two):
            m.receive(2, s, plan_with_terminal(zigzag[s], s))
    assert memory.trend(2, 10) == pytest.approx((zigzag[10] - zigzag[5]) / 5, rel=1e-12)
    assert memory.trend(2, 9) == pytest.approx((zigzag[9] - zigzag[3]) / 6, rel=1e-12)
    assert two.trend(2, 10) == pytest.approx((zigzag[10] - zigzag[8]) / 2, rel=1e-12)
    plans, _ = memory.usable(14, [2])  # made at 10, used at 14: three steps late
    assert plans[2][-1, THETA] == pytest.approx(zigzag[10] + 3 * memory.trend(2, 10))
    # enough is kept for the baseline: a long run of plans, then a loss
    for s in range(12, 40):
        memory.receive(2, s, plan_with_terminal(0.5 + 1e-3 * s, s))
    assert memory.trend(2, 39) == pytest.approx(1e-3, rel=1e-9)
    with pytest.raises(ScenarioError, match=r"controller.trend_steps: must lie in 2\.\.1000"):
        Scenario().replace("controller", stale_plans="extrapolate", trend_steps=1)


def test_a_neighbor_on_a_linear_course_is_predicted_exactly_when_its_plans_are_lost():
    """Time-aligned: what the lost plans would have said, for a terminal moving linearly."""
    memory = PlanMemory(PlanSettings(max_plan_age=10, stale_plans="extrapolate"))
    slope = 2.5e-4
    for s in range(6):
        memory.receive(1, s, plan_with_terminal(1.0 + slope * s, s))
    for k in range(7, 12):  # plans made at 6 .. k - 1 never came
        plans, _ = memory.usable(k, [1])
        assert plans[1][-1, THETA] == pytest.approx(1.0 + slope * (k - 1), rel=1e-13)


def test_with_a_link_delay_the_trend_is_still_found():
    """Plans come in as they are made but are used ``delay`` steps later: the baseline of
    the plan due must still be remembered, also when one plan was lost."""
    for delay in (1, 2, 5):
        memory = PlanMemory(
            PlanSettings(max_plan_age=10, stale_plans="extrapolate"), delay_steps=delay
        )
        slope = 1e-4
        for s in range(20):
            if s != 19 - delay:  # the plan due at step 20 is lost
                memory.receive(6, s, plan_with_terminal(slope * s, s))
        plans, stale = memory.usable(20, [6])
        due = 18 - delay  # its predecessor, one step late
        assert stale == {6}
        assert plans[6][-1, THETA] == pytest.approx(slope * 19, rel=1e-9), delay
        assert memory.trend(6, due) == pytest.approx(slope, rel=1e-9)


def test_the_trend_is_taken_across_the_wrap_at_pi():
    """A neighbor whose plans start from its sensed angle, wrapped, crosses +-pi: its
    terminals jump by 2 pi between two plans, its trend must not."""
    memory = PlanMemory(PlanSettings(max_plan_age=5, stale_plans="extrapolate"))
    memory.receive(2, 0, plan_with_terminal(np.pi - 1e-3, 0))
    memory.receive(2, 2, plan_with_terminal(-np.pi + 1e-3, 2))
    assert memory.trend(2, 2) == pytest.approx(1e-3, rel=1e-9)


def test_with_no_earlier_baseline_or_after_a_restart_the_plan_is_held():
    memory = PlanMemory(PlanSettings(max_plan_age=5, stale_plans="extrapolate"))
    memory.receive(3, 6, plan_with_terminal(0.5, 6))
    memory.receive(3, 7, plan_with_terminal(0.9, 7))  # one step apart: no trend yet
    plans, _ = memory.usable(10, [3])
    np.testing.assert_array_equal(plans[3], shift_plan(plan_with_terminal(0.9, 7), 2))
    memory.receive(3, 9, plan_with_terminal(1.1, 9))
    assert memory.trend(3, 9) == pytest.approx((1.1 - 0.9) / 2)
    memory.drop_made_before(9)  # a restarted agent forgets what it knew
    assert memory.trend(3, 9) == 0.0


def test_extrapolate_plan_keeps_the_shape_and_caps_the_shift_like_shift_plan():
    plan = plan_with_terminal(0.0, 0)
    np.testing.assert_array_equal(extrapolate_plan(plan, 0, 1.0), plan)
    far = extrapolate_plan(plan, 50, 0.01)  # beyond the plan: every state is its last, moved on
    assert far.shape == plan.shape
    np.testing.assert_allclose(far[:, THETA], 0.01 * (50 - HORIZON + 1 + np.arange(HORIZON)))


def test_a_limit_moves_on_only_that_many_steps_past_the_plan_then_holds():
    plan = plan_with_terminal(0.0, 0)
    far = extrapolate_plan(plan, 50, 0.01, limit=10)
    np.testing.assert_array_equal(far[:, THETA], np.full(HORIZON, 0.1))  # 10 steps, then held
    near = extrapolate_plan(plan, 3, 0.01, limit=10)  # within the limit: no difference
    np.testing.assert_array_equal(near, extrapolate_plan(plan, 3, 0.01))
    memory = PlanMemory(
        PlanSettings(max_plan_age=30, stale_plans="extrapolate", extrapolate_steps=4)
    )
    for s, terminal in ((2, 0.10), (4, 0.16)):
        memory.receive(8, s, plan_with_terminal(terminal, s))
    plans, _ = memory.usable(15, [8])  # made at 4, used at 15: ten steps late
    assert plans[8][-1, THETA] == pytest.approx(0.16 + 4 * 0.03)
    np.testing.assert_array_equal(np.delete(plans[8], THETA, 1), np.delete(shift_plan(
        plan_with_terminal(0.16, 4), 10), THETA, 1))  # fmt: skip


def test_the_scenario_refuses_an_unknown_plan_mode():
    with pytest.raises(ScenarioError, match="controller.stale_plans: must be one of hold, "):
        Scenario().replace("controller", stale_plans="guess")


# Gilbert-Elliott -----------------------------------------------------------------------------


def burst_lengths(row) -> list[int]:
    out, n = [], 0
    for lost in row:
        if lost:
            n += 1
        elif n:
            out.append(n)
            n = 0
    return out


def test_bursts_have_the_mean_rate_and_length_asked_for_and_are_deterministic():
    faults = LinkFaults(seed=11, drop=0.3, loss_model="gilbert-elliott", burst_steps=6.0)
    links = [(s, r) for s in range(6) for r in range(6) if s != r]
    lost = np.array([[faults.dropped(s, r, k) for k in range(1500)] for s, r in links])
    _chain_block.cache_clear()  # drawn again, not served from the cache
    again = np.array([[faults.dropped(s, r, k) for k in range(1500)] for s, r in links])
    np.testing.assert_array_equal(lost, again)
    # Bursty draws are correlated: allow for an effective sample ~ n / burst length.
    n_eff = lost.size / 6.0
    assert abs(lost.mean() - 0.3) < 4 * np.sqrt(0.3 * 0.7 / n_eff)
    lengths = burst_lengths(np.hstack([np.append(row, False) for row in lost]))
    assert np.mean(lengths) == pytest.approx(6.0, rel=0.12)
    iid = LinkFaults(seed=11, drop=0.3)
    iid_lengths = burst_lengths([iid.dropped(0, 1, k) for k in range(20000)])
    assert np.mean(iid_lengths) == pytest.approx(1 / 0.7, rel=0.08), "independent: 1/(1-p)"


def test_the_chain_carries_on_across_its_blocks_of_draws():
    """P(bad at k+1 | bad at k) = 1 - 1/L everywhere, also where one block of draws ends."""
    faults = LinkFaults(seed=5, drop=0.4, loss_model="gilbert-elliott", burst_steps=10.0)
    stay_inside, stay_across, n_inside, n_across = 0, 0, 0, 0
    for s in range(40):
        bad = [faults.link_bad(s, s + 1, k) for k in range(240, 272)]
        for i in range(len(bad) - 1):
            if bad[i]:
                across = 240 + i == 255
                stay_across += across and bad[i + 1]
                n_across += across
                stay_inside += (not across) and bad[i + 1]
                n_inside += not across
    assert stay_inside / n_inside == pytest.approx(0.9, abs=0.04)
    assert n_across >= 5 and stay_across >= n_across - 3, "a burst does not end at a block edge"


def test_a_partial_burst_loss_and_the_json_form():
    faults = LinkFaults(
        seed=2, drop=0.2, loss_model="gilbert-elliott", burst_steps=4.0, burst_loss=0.5
    )
    lost = [faults.dropped(s, 0, k) for s in range(1, 9) for k in range(1000)]
    assert np.mean(lost) == pytest.approx(0.2, abs=0.03)
    assert from_jsonable(LinkFaults, json.loads(json.dumps(to_jsonable(faults))), "f") == faults


def test_an_unreachable_mean_for_the_bursts_is_refused():
    enter, leave = gilbert_elliott_rates(0.3, 5.0, 1.0)
    assert leave == 0.2 and enter / (enter + leave) == pytest.approx(0.3)
    with pytest.raises(ValueError, match="must be <= 0.5 with link_burst_steps = 1"):
        gilbert_elliott_rates(0.6, 1.0, 1.0)


# Options and their errors ----------------------------------------------------------------


@pytest.mark.parametrize(
    ("section", "change", "named"),
    [
        ("controller", {"stale_plans": "guess"}, "controller.stale_plans"),
        ("controller", {"extrapolate_steps": 5}, "controller.extrapolate_steps"),  # with hold
        (
            "controller",
            {"stale_plans": "extrapolate", "extrapolate_steps": -1},
            "controller.extrapolate_steps",
        ),  # fmt: skip
        ("controller", {"trend_steps": 6}, "controller.trend_steps"),  # with hold
        (
            "controller",
            {"stale_plans": "extrapolate", "trend_steps": 1},
            "controller.trend_steps",
        ),  # fmt: skip
        ("faults", {"link_loss": "bursty"}, "faults.link_loss"),
        ("faults", {"link_burst_steps": 0.5}, "faults.link_burst_steps"),
        ("faults", {"link_burst_loss": 0.0}, "faults.link_burst_loss"),
        ("faults", {"link_loss": "gilbert-elliott", "link_drop": 0.9}, "faults.link_drop"),
    ],
)
def test_bad_loss_options_are_refused_naming_the_field(section, change, named):
    with pytest.raises(ScenarioError, match=named.replace(".", r"\.")):
        Scenario().replace(section, **change)


def test_the_command_line_names_the_flag_of_a_bad_burst(tmp_path):
    out = tmp_path / "never"
    args = ["--link-loss", "gilbert-elliott", "--link-drop", "0.9", "--link-burst", "1"]
    assert_refused(ringmpc("run", *args, "--out", str(out)), "--link-drop", out)
    assert_refused(ringmpc("run", "--stale-plans", "x", "--out", str(out)), "--stale-plans", out)
    late = ["--stale-plans", "extrapolate", "--extrapolate-steps", "-2"]
    assert_refused(ringmpc("run", *late, "--out", str(out)), "--extrapolate-steps", out)
    held = ["--extrapolate-steps", "10"]  # the limit of an extrapolation that is not asked for
    assert_refused(ringmpc("run", *held, "--out", str(out)), "--extrapolate-steps", out)
    short = ["--stale-plans", "extrapolate", "--trend-steps", "1"]
    assert_refused(ringmpc("run", *short, "--out", str(out)), "--trend-steps", out)
    assert_refused(ringmpc("run", "--trend-steps", "6", "--out", str(out)), "--trend-steps", out)


# The closed loop -----------------------------------------------------------------------------


def small(drop=0.0, loss="independent", stale="hold", age=3) -> Scenario:
    return (
        Scenario()
        .replace("ring", satellites=12, deorbit=2)
        .replace("run", steps=150)
        .replace("controller", stale_plans=stale)
        .replace("faults", link_drop=drop, link_loss=loss, max_plan_age=age, seed=1)
    )


def final_error_km(scenario: Scenario) -> float:
    return summarize(run_in_process(scenario))["position_error_km"]["mean"]


def test_time_aligned_plans_keep_the_ring_converging_under_loss():
    """The remedy is the paper's loop without loss, bit for bit; under 30 % loss it keeps
    the no-loss error where shift and hold loses ground, and bursts most of all."""
    hold = run_in_process(small())
    ext = run_in_process(small(stale="extrapolate", age=30))
    np.testing.assert_array_equal(hold.traces.eci_m, ext.traces.eci_m)
    clean = summarize(hold)["position_error_km"]["mean"]
    assert final_error_km(small(0.3, stale="extrapolate", age=30)) < 1.1 * clean
    assert final_error_km(small(0.3)) > 1.15 * clean
    bursty_hold = final_error_km(small(0.3, "gilbert-elliott"))
    bursty_ext = final_error_km(small(0.3, "gilbert-elliott", "extrapolate", 30))
    assert bursty_ext < 0.5 * bursty_hold and bursty_ext < 1.5 * clean


def test_a_longer_trend_baseline_carries_the_ring_through_bursts():
    """trend_steps = 16 is the paper's loop without loss, bit for bit; under 50 % bursty loss
    it ends far below the 2-step trend and near its own figure under independent loss."""
    remedy = {"stale_plans": "extrapolate", "extrapolate_steps": 10}
    clean = run_in_process(small().replace("controller", **remedy, trend_steps=16))
    np.testing.assert_array_equal(clean.traces.eci_m, run_in_process(small()).traces.eci_m)
    bursty = small(0.5, "gilbert-elliott", age=30).replace("controller", **remedy)
    two = final_error_km(bursty)
    sixteen = final_error_km(bursty.replace("controller", trend_steps=16))
    independent = final_error_km(
        bursty.replace("controller", trend_steps=16).replace("faults", link_loss="independent")
    )
    assert sixteen < 0.7 * two
    assert sixteen < 1.2 * independent


def test_the_error_history_ends_at_the_final_error():
    result = summarize(run_in_process(small().replace("run", steps=30)))
    history = result["position_error_history_km"]
    assert history["steps"] == [0, 25, 30]
    assert history["mean"][-1] == result["position_error_km"]["mean"]


# The study -----------------------------------------------------------------------------------

TINY_STUDY = LinkStudyParams(
    scenarios=2, drops=(0.0, 0.3), satellites=8, deorbit=2, steps=12,
    variants=("fd-mpc", "dmpc-is", "dmpc-is+extrapolate+age30"),
)  # fmt: skip


def test_the_study_grid_runs_fd_mpc_once_and_each_link_variant_per_model_and_drop():
    specs = expand(TINY_STUDY)
    assert len(specs) == 2 * (1 + 2 * (1 + 2))
    assert len({s.name for s in specs}) == len(specs)
    spec = next(s for s in specs if s.name == "dmpc-is+extrapolate+age30-ge-d30-s1")
    s = spec.scenario()
    assert (s.controller.stale_plans, s.faults.max_plan_age) == ("extrapolate", 30)
    assert (s.faults.link_loss, s.faults.link_drop, s.ring.seed) == ("gilbert-elliott", 0.3, 1)


def test_the_cooperative_variants_differ_by_the_drift_prediction_alone():
    params = dataclasses.replace(TINY_STUDY, variants=("dmpc-coop", "dmpc-coop+drift"))
    specs = {s.variant: s for s in expand(params) if s.name.endswith("-iid-d30-s0")}
    plain, drift = (specs[v].scenario() for v in ("dmpc-coop", "dmpc-coop+drift"))
    assert (plain.controller.coop_drift, drift.controller.coop_drift) == (0.0, 0.6)
    assert drift.replace("controller", coop_drift=0.0) == plain
    # a run of one is never taken for a run of the other when a study resumes
    assert not specs["dmpc-coop+drift"].matches({"scenario": plain.to_dict()})
    assert specs["dmpc-coop+drift"].matches({"scenario": drift.to_dict()})


def test_the_early_stopping_variant_is_the_shipped_coop_scenario_under_loss():
    params = dataclasses.replace(TINY_STUDY, variants=("dmpc-coop+drift+tol",))
    spec = next(s for s in expand(params) if s.name.endswith("-iid-d30-s0"))
    shipped = load_scenario(Path(__file__).resolve().parents[1] / "scenarios" / "coop-p2.toml")
    assert spec.scenario().controller == dataclasses.replace(
        shipped.controller, neighbors=spec.scenario().controller.neighbors
    )


@pytest.mark.swarm
def test_the_study_runs_resumes_and_reports_what_its_runs_say(tmp_path):
    out = tmp_path / "study"
    total, ran = run_study(TINY_STUDY, out, jobs=2)
    assert (total, ran) == (14, 14)
    assert run_study(TINY_STUDY, out, jobs=2) == (14, 0), "a finished study runs nothing again"
    assert load_params(out) == TINY_STUDY
    written = write_links_report(out, TINY_STUDY)
    assert [p.name for p in written] == ["links.md", "links.json", "links.png"]
    report = json.loads((out / "report" / "links.json").read_text())
    # Recompute one cell from the run folders themselves.
    runs = {}
    for folder in (out / "runs").iterdir():
        r = json.loads((folder / "result.json").read_text())
        runs[folder.name] = r["position_error_km"]["mean"]
    cell = next(
        c for c in report["cells"]
        if (c["variant"], c["model"], c["drop"]) == ("dmpc-is", "gilbert-elliott", 0.3)
    )  # fmt: skip
    errors = [runs[f"dmpc-is-ge-d30-s{j}"] for j in range(2)]
    ratios = [runs[f"dmpc-is-ge-d30-s{j}"] / runs[f"dmpc-is-noloss-d00-s{j}"] for j in range(2)]
    assert cell["position_error_km"]["mean"] == pytest.approx(np.mean(errors))
    assert cell["position_error_km"]["std"] == pytest.approx(np.std(errors, ddof=1))
    assert cell["ratio_to_no_drop"]["mean"] == pytest.approx(np.mean(ratios))
    flat = [c for c in report["cells"] if c["variant"] == "fd-mpc"]
    assert len(flat) == 4 and len({c["position_error_km"]["mean"] for c in flat}) == 1
    assert len(collect(out, TINY_STUDY)) == 14
    proc = ringmpc("report", str(out))
    assert proc.returncode == 0 and "links.png" in proc.stdout


def test_a_bad_study_is_refused_naming_the_flag_and_writes_nothing(tmp_path):
    out = tmp_path / "never"
    assert_refused(ringmpc("links", "--out", str(out), "--variants", "dmpc-x"), "--variants", out)
    assert_refused(ringmpc("links", "--out", str(out), "--drops", "0,1.5"), "--drops", out)
    assert_refused(ringmpc("links", "--out", str(out), "--drops", "0.001,0.004"), "--drops", out)
    dup = ringmpc("links", "--out", str(out), "--models", "independent,independent")
    assert_refused(dup, "--models", out)
    # A run the scenario refuses: named by its flag, before anything runs.
    assert_refused(ringmpc("links", "--out", str(out), "--neighbors", "40"), "--neighbors", out)
    assert_refused(ringmpc("links", "--out", str(out), "--steps", "200000"), "--steps", out)
    with pytest.raises(SweepError, match="--drops"):
        expand(LinkStudyParams(drops=(0.0, 0.9), burst_steps=1.0))


@pytest.mark.swarm
def test_the_swarm_flies_the_bursty_loss_and_the_remedy_as_the_run_does(tmp_path):
    from tests.test_faults import swarm_equals_run

    scenario = (
        Scenario()
        .replace("ring", satellites=8, deorbit_ids=[2, 5], deorbit=2)
        .replace("run", steps=20)
        .replace("controller", stale_plans="extrapolate", extrapolate_steps=2, trend_steps=3)
        .replace(
            "faults",
            link_drop=0.4,
            link_loss="gilbert-elliott",
            link_burst_steps=3.0,
            max_plan_age=30,
            seed=4,
        )  # fmt: skip
    )
    totals = swarm_equals_run(scenario, tmp_path)
    assert totals["dropped"] > 0 and totals["plan_shifted"] > 0
    # the limit of two steps and the 3-step trend are in play: without either the run differs
    # from the swarm's (which is the run's with both, checked above)
    swarm, _ = load_traces(tmp_path / "swarm" / "swarm_traces.npz")
    for change in ({"extrapolate_steps": 0}, {"trend_steps": 2}):
        other = run_in_process(scenario.replace("controller", **change))
        assert not np.array_equal(swarm.accel_rtn_m_s2, other.traces.accel_rtn_m_s2), change
