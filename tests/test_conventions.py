"""The paper's unstated conventions as scenario options (docs/CALIBRATION.md): each one against
an independent statement (the dense DAQP oracle, the closed-form orbit), the defaults
unchanged, and a sweep over a base scenario file."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from ringmpc.agents.central import CentralController
from ringmpc.agents.model import THETA
from ringmpc.agents.qp import LocalQP, ScaledModel
from ringmpc.orchestrator.experiments.sweep import SweepError, SweepParams, run_sweep
from ringmpc.orchestrator.scenario import Scenario, ScenarioError, build, load_scenario
from ringmpc.orchestrator.sim.runner import make_plant
from tests.cli_main import ringmpc_in_process as ringmpc
from tests.qp_oracle import central_problem, local_problem, objective, solve_box_qp
from tests.test_bad_input import assert_refused
from tests.test_qp import hard_case


def readings():
    return [
        {"input_weight_unit": "m_s2"},
        {"input_weight_unit": "newton"},
        {"input_cost_from_step": 1},
        {"input_weight_unit": "m_s2", "input_cost_from_step": 1},
    ]


@pytest.mark.parametrize(
    "reading", readings(), ids=lambda r: ",".join(f"{k}={v}" for k, v in r.items())
)
def test_each_cost_reading_solves_its_own_qp_exactly(reading, rng):
    params = build(Scenario().replace("conventions", **reading)).params
    qp = LocalQP(ScaledModel(params))
    for k in range(40):
        x0, offset = hard_case(rng, k)
        h, f = local_problem(params, x0, x0[THETA] + offset)
        expected = solve_box_qp(h, f)
        v = qp.solve(x0, offset).v.ravel()
        j_ours, j_ref = objective(h, f, v), objective(h, f, expected)
        assert j_ours - j_ref <= 1e-6 * max(1.0, abs(j_ref)), (k, j_ours, j_ref)


def test_the_input_weight_units_scale_alpha_u_by_u_max_squared():
    """alpha_u on u in m/s^2 is alpha_u * u_max^2 on u / u_max; in N, alpha_u * thrust^2."""
    s = Scenario()
    u_max, thrust = s.controller.thrust_n / s.controller.mass_kg, s.controller.thrust_n
    for unit, factor in (("m_s2", u_max**2), ("newton", thrust**2)):
        reading = ScaledModel(build(s.replace("conventions", input_weight_unit=unit)).params)
        same = ScaledModel(replace(build(s).params, alpha_u=s.controller.alpha_u * factor))
        np.testing.assert_allclose(reading.h0, same.h0, rtol=1e-14, atol=0)


def test_the_literal_cost_leaves_u0_unweighed_and_the_joint_qp_follows(rng):
    params = build(Scenario().replace("conventions", input_cost_from_step=1)).params
    model = ScaledModel(params)
    assert model.w_u[:2].tolist() == [0.0, 0.0] and np.all(model.w_u[2:] == params.alpha_u)
    thetas = np.array([0.3, 0.9, 1.5, 2.1, 2.7, 3.3])
    x0s = np.zeros((6, 6))
    x0s[:, 0], x0s[:, 1] = np.linspace(-300, 300, 6), thetas
    decisions = CentralController(params, 2).decide_all(dict(enumerate(x0s)))
    v = np.concatenate([decisions[i].qp.v.ravel() for i in range(6)])
    h, f = central_problem(params, x0s, 2)
    expected = solve_box_qp(h, f)
    assert objective(h, f, v) - objective(h, f, expected) <= 1e-9 * abs(objective(h, f, expected))


def test_a_chief_off_the_keplerian_rate_sees_the_ring_drift_at_the_rate_difference():
    """Circular satellites at R, a chief of period 16 Ts: theta(t) = (n_kep - n_chief) t."""
    s = Scenario().replace("conventions", chief_period_s=16 * 355.0)
    ref = build(s).reference
    n_kep = np.sqrt(ref.mu_m3_s2 / ref.radius_m**3)
    n_chief = 2 * np.pi / (16 * 355.0)
    assert ref.mean_motion_rad_s == pytest.approx(n_chief, rel=1e-15)
    assert build(s).params.mean_motion_rad_s == ref.mean_motion_rad_s, "the controllers' n too"
    assert abs(n_kep - n_chief) / n_kep > 4e-4, "the paper's 16 Ts is 0.05 % off"
    plant = make_plant(s)
    np.testing.assert_allclose(plant.cylindrical()[:, 4], n_kep - n_chief, rtol=1e-9)
    zero = np.zeros((len(plant.ids), 3))
    for _ in range(4):
        plant.advance(zero)
    cyl = plant.cylindrical()
    t = 4 * 355.0
    expected = (2 * np.pi * np.array(plant.ids) / 40 + (n_kep - n_chief) * t) % (2 * np.pi)
    np.testing.assert_allclose(cyl[:, 1], expected, atol=1e-8)
    np.testing.assert_allclose(cyl[:, 0], 0.0, atol=1e-2)  # still on the circle (m)


def test_the_defaults_are_the_formulas_ringmpc_had():
    """The default readings give exactly the cost and the start the code had before the
    options: alpha_u on every input as a fraction of u_max, a ring at rest in a Keplerian
    chief's frame."""
    from ringmpc.plant.frames import cylindrical_to_eci
    from ringmpc.plant.world import ring_initial_state

    s = Scenario()
    m = ScaledModel(build(s).params)
    np_ = s.controller.horizon
    wg = m.gamma_rho * m.w_rho[:, None]
    before = 2.0 * (s.controller.alpha_u * np.eye(2 * np_) + m.gamma_rho.T @ wg)
    np.testing.assert_array_equal(m.h0, before)
    ref = build(s).reference
    assert ref.mean_motion_rad_s == np.sqrt(ref.mu_m3_s2 / ref.radius_m**3)
    cyl = np.zeros((40, 6))
    cyl[:, 1] = 2.0 * np.pi * np.arange(40) / 40
    np.testing.assert_array_equal(ring_initial_state(40, ref), cylindrical_to_eci(cyl, 0.0, ref))


@pytest.mark.parametrize(
    ("change", "named"),
    [
        ({"input_weight_unit": "kg"}, "conventions.input_weight_unit"),
        ({"input_cost_from_step": 2}, "conventions.input_cost_from_step"),
        ({"chief_period_s": 100.0}, "conventions.chief_period_s"),
    ],
)
def test_a_bad_convention_is_refused_naming_it(change, named):
    with pytest.raises(ScenarioError, match=named.replace(".", r"\.")):
        Scenario().replace("conventions", **change)


# A sweep over a base scenario ------------------------------------------------------------

BASE_TOML = """
[orbit]
altitude_m = 550e3
[conventions]
input_weight_unit = "m_s2"
[faults]
link_drop = 0.1
[run]
steps = 4
[ring]
satellites = 9
deorbit = 2
"""


@pytest.mark.swarm
def test_a_sweep_runs_every_run_on_the_base_scenario(tmp_path):
    path = tmp_path / "base.toml"
    path.write_text(BASE_TOML)
    out = tmp_path / "sweep"
    proc = ringmpc(
        "sweep", "--scenario", str(path), "--scenarios", "2", "--neighbors", "2",
        "--controllers", "fd-mpc,dmpc-is", "--out", str(out), "--jobs", "2",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "4 runs" in proc.stdout
    for folder in (out / "runs").iterdir():
        result = json.loads((folder / "result.json").read_text())
        s = result["scenario"]
        assert s["orbit"]["altitude_m"] == 550e3 and s["faults"]["link_drop"] == 0.1
        assert s["conventions"]["input_weight_unit"] == "m_s2"
        assert (s["ring"]["satellites"], s["run"]["steps"]) == (9, 4), "the file's ring and steps"
        assert result["steps"] == 4
    # Resuming over another base is refused, naming what differs; nothing is run.
    path.write_text(BASE_TOML.replace("550e3", "600e3"))
    proc = ringmpc(
        "sweep", "--scenario", str(path), "--scenarios", "2", "--neighbors", "2",
        "--controllers", "fd-mpc,dmpc-is", "--out", str(out),
    )  # fmt: skip
    assert proc.returncode == 2 and "base" in proc.stderr


def test_without_a_base_file_errors_name_the_sweeps_own_flags(tmp_path):
    out = tmp_path / "never"
    proc = ringmpc("sweep", "--sats", "4", "--deorbit", "2", "--out", str(out))
    assert_refused(proc, "--neighbors", out)
    assert "--scenario" not in proc.stderr


def test_a_bad_base_scenario_is_refused_before_anything_runs(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[conventions]\ninput_weight_unit = 'furlong'\n")
    out = tmp_path / "never"
    args = ["sweep", "--scenario", str(path), "--out", str(out)]
    assert_refused(ringmpc(*args), "conventions.input_weight_unit", out)
    crash = tmp_path / "crash.toml"
    crash.write_text("[faults]\ncrashes = [[39, 10]]\n")  # sat 39 is deorbited in some draws
    params = SweepParams(
        scenarios=10, neighbors=(2,), controllers=("dmpc-is",), steps=20,
        base=load_scenario(crash).to_dict(),
    )  # fmt: skip
    with pytest.raises(SweepError, match=r"--scenario: scenario 6 \(seed 6\): faults\.crashes"):
        run_sweep(params, tmp_path / "never2", jobs=1)
    assert not (tmp_path / "never2").exists()
