"""Feed-forward of the forces a satellite models on board (agents/feedforward.py).

Physics against an independent computation: the modelled acceleration, averaged over a step
from the navigation fix alone, equals the plant's compiled drag and solar pressure averaged
along the satellite's integrated orbit, in that orbit's own radial and along-track axes. In
closed loop the ring under drag keeps no standing radial error (the offset an MPC that weighs
its input otherwise keeps) and spends what drag needs. Off, and under two-body, nothing
changes: no fix is sent, no thrust is added. The swarm flies it as the run does."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ringmpc.agents.configs import OnBoardForces
from ringmpc.agents.feedforward import FeedForward
from ringmpc.orchestrator.scenario import Scenario, ScenarioError, build
from ringmpc.orchestrator.sim.results import summarize
from ringmpc.orchestrator.sim.runner import run_in_process
from ringmpc.plant.forces import ForceModel, Perturbations, Spacecraft

MU = 3.986004418e14
CRAFT = (200.0, 4.0, 2.2, 3.0, 1.3)  # mass kg, drag area m^2, Cd, SRP area m^2, Cr
DRAG_RING = {
    "ring.satellites": 8, "ring.deorbit": 1, "ring.deorbit_ids": [3], "run.steps": 400,
    "plant.forces": ["two-body", "drag"], "plant.density": "exponential",
    "plant.drag_area_m2": 20.0,
}  # fmt: skip


def circular_state(radius_m: float, inc_rad: float, u_rad: float) -> np.ndarray:
    speed = math.sqrt(MU / radius_m)
    cu, su, ci, si = math.cos(u_rad), math.sin(u_rad), math.cos(inc_rad), math.sin(inc_rad)
    r = radius_m * np.array([cu, su * ci, su * si])
    v = speed * np.array([-su, cu * ci, cu * si])
    return np.concatenate([r, v])


def plant_average_rtn(pert: Perturbations, x0: np.ndarray, t0_s: float, dt_s: float):
    """The plant's perturbing acceleration averaged over [t0, t0 + dt] along the two-body
    orbit from x0, in each point's radial and along-track axes (400 points)."""

    def rhs(_t, x):
        r = x[:3]
        return np.concatenate([x[3:], -MU * r / np.linalg.norm(r) ** 3])

    times = np.linspace(0.0, dt_s, 401)
    path = solve_ivp(rhs, (0.0, dt_s), x0, t_eval=times, rtol=1e-11, atol=1e-6).y.T
    out = np.zeros((len(times), 2))
    for j, (t, x) in enumerate(zip(times, path, strict=True)):
        a = pert.accel(t0_s + t, x[None, :3], x[None, 3:])[0]
        radial = x[:3] / np.linalg.norm(x[:3])
        normal = np.cross(x[:3], x[3:])
        along = np.cross(normal / np.linalg.norm(normal), radial)
        out[j] = a @ radial, a @ along
    return np.trapezoid(out, times, axis=0) / dt_s


@pytest.mark.parametrize("density", ["harris-priester", "exponential"])
def test_the_modelled_acceleration_is_the_plants_averaged_along_the_orbit(density):
    from ringmpc.agents.params import MpcParams

    radius, dt = 6928e3, 355.0
    params = MpcParams(radius_m=radius, mean_motion_rad_s=math.sqrt(MU / radius**3), dt_s=dt)
    onboard = OnBoardForces(forces=("drag", "srp"), density=density, craft=CRAFT)
    ff = FeedForward(onboard, params)
    model = ForceModel(forces=("two-body", "drag", "srp"), density=density)
    craft = Spacecraft(*((v,) for v in CRAFT))
    pert = Perturbations(model, craft, MU)
    worst = 0.0
    for k, u in enumerate(np.linspace(0.0, 2 * math.pi, 12, endpoint=False)):
        x0 = circular_state(radius, math.radians(53.0), u)
        step = 7 * k
        mine = ff.accel_rtn(5, step, x0)
        theirs = plant_average_rtn(pert, x0, step * dt, dt)
        assert mine[2] == 0.0  # the normal axis is left alone
        scale = np.linalg.norm(theirs)
        worst = max(worst, float(np.linalg.norm(mine[:2] - theirs) / scale))
    # three midpoints against 400 points: the step's turn of 22 deg, and a shadow's edge
    # inside a step, cost under half a per cent (measured: 0.45 % at worst)
    assert worst < 0.01, worst


def test_a_ring_under_drag_keeps_no_standing_radial_error():
    """Without the feed-forward the MPC holds the ring where its input weight balances the
    drag: 0.85 m low on average over the last 50 steps and every satellite. With it the
    ring flies at the reference radius, for no more delta-v (m)."""
    mean_rho, result = {}, {}
    for ff in ([], ["drag"]):
        run = build(Scenario().with_fields(DRAG_RING | {"controller.feedforward": ff}))
        out = run_in_process(run)
        mean_rho[bool(ff)] = float(out.traces.cyl[-50:, :, 0].mean())
        result[bool(ff)] = summarize(out)
    assert mean_rho[False] < -0.5, mean_rho
    assert abs(mean_rho[True]) < 0.1 * abs(mean_rho[False]), mean_rho
    # holding against drag costs drag's own (within 3 %), and no more than without
    keeping = result[True]["station_keeping"]
    assert keeping["delta_v_m_s_per_sat_year"] == pytest.approx(
        keeping["drag_m_s_per_sat_year"], rel=0.03
    )
    assert result[True]["delta_v_m_s"] <= 1.001 * result[False]["delta_v_m_s"]


def test_forces_are_modelled_where_they_act_and_nowhere_else():
    def built(fields):
        run = build(Scenario().with_fields(fields))
        return run.agent.onboard.forces, run.central.onboard.forces, run.world.navigation_fix

    assert built({}) == ((), (), False)  # the paper: nothing modelled, no fix sent
    every = ["two-body", "zonal", "drag", "srp", "sun", "moon"]
    assert built({"plant.forces": every}) == (("drag", "srp"), ("drag", "srp"), True)
    assert built({"plant.forces": ["two-body", "j2"]}) == ((), (), False)
    assert built({"plant.forces": every, "controller.feedforward": []}) == ((), (), False)
    one = {"plant.forces": every, "controller.feedforward": ["drag"]}
    assert built(one) == (("drag",), ("drag",), True)
    run = build(Scenario().with_fields(DRAG_RING | {"plant.ballistic_spread": 0.3}))
    assert run.agent.onboard.craft[1] == 20.0  # the nominal area, never the seeded spread


def test_off_sends_no_fix_and_on_sends_the_plants_own_state():
    """feedforward = [] under drag: no sensing carries a fix (the messages are the paper's).
    On: each carries its satellite's own ECI state, exactly the plant's."""
    from ringmpc.plant.protocol import PlantProtocol, PutSense

    fields = DRAG_RING | {"run.steps": 3}
    for fields_, fixed in ((fields | {"controller.feedforward": []}, False), (fields, True)):
        plant = PlantProtocol(build(Scenario().with_fields(fields_)).world, 1.0, 1.0, lambda: 0.0)
        senses = [p.message for p in plant._publish(0.0) if isinstance(p, PutSense)]
        assert senses and all((s.own_eci_m is not None) == fixed for s in senses)
        if fixed:
            rows = [plant.col[s.sat] for s in senses]
            assert np.array_equal(np.array([s.own_eci_m for s in senses]),
                                  plant.plant.state_eci[rows])  # fmt: skip


@pytest.mark.parametrize(
    "kind", ["dmpc-is", "fd-mpc", "centmpc", "dmpc-coop", "spacing-law", "spacing-consensus"]
)
def test_every_controller_thrusts_its_command_less_the_modelled_forces(kind):
    """The wiring (the physics is the test above): at step 0, the same states either way,
    the thrust with drag and solar pressure modelled is the one without less exactly what the
    on-board model gives for that step, held to the box (plugins included)."""
    fields = DRAG_RING | {"run.steps": 1, "controller.kind": kind,
                          "plant.forces": ["two-body", "drag", "srp"]}  # fmt: skip
    if kind == "centmpc":
        fields["controller.neighbors"] = 2
    runs = {}
    for ff in ([], ["auto"]):
        run = build(Scenario().with_fields(fields | {"controller.feedforward": ff}))
        runs[bool(ff)] = (run, run_in_process(run).traces)
    run, on = runs[True]
    off = runs[False][1]
    model = FeedForward(run.agent.onboard, run.params)
    modelled = np.array([model.accel_rtn(sat, 0, on.eci_m[0, c])
                         for c, sat in enumerate(on.ids)])  # fmt: skip
    assert np.abs(modelled[:, :2]).min() > 0.0
    u_max = run.params.u_max_m_s2  # a command on the box's edge stays on it
    expected = np.clip(off.accel_rtn_m_s2[0] - modelled, -u_max, u_max)
    gap = np.abs(on.accel_rtn_m_s2[0] - expected)
    assert gap.max() < 1e-15, gap.max()


def test_the_agent_models_the_step_it_decides():
    """The protocol passes the pending sensing's step and fix: at step 37 the thrust is the
    command less the model of step 37 (the Sun of its mid-time), not of any other."""
    from ringmpc.agents.controllers import Decision
    from ringmpc.agents.protocol import AgentProtocol
    from ringmpc.messages.schemas import Sensing

    run = build(Scenario().with_fields(DRAG_RING | {"plant.forces": ["two-body", "drag", "srp"]}))
    agent = AgentProtocol(run.agent.for_sat(5), lambda: 0.0)
    fix = circular_state(6928e3, math.radians(53.0), 1.0)
    agent.pending = Sensing(37, 5, np.zeros(6), (), np.zeros((0, 6)), own_eci_m=fix)
    command = np.array([1e-4, -2e-4, 0.0])
    decision = Decision(command, np.zeros((1, 6)), 0.0, None, None)  # type: ignore[arg-type]
    thrust = agent.with_feedforward(decision).accel_rtn_m_s2
    model = FeedForward(run.agent.onboard, run.params)
    assert np.array_equal(thrust, command - model.accel_rtn(5, 37, fix))
    assert not np.array_equal(thrust, command - model.accel_rtn(5, 36, fix))


@pytest.mark.parametrize(
    ("fields", "words"),
    [
        ({"controller.feedforward": ["srp"], "plant.forces": ["two-body", "drag"]},
         "controller.feedforward: srp not in plant.forces"),
        ({"controller.feedforward": ["auto", "drag"], "plant.forces": ["two-body", "drag"]},
         'controller.feedforward: ["auto"], or each of drag, srp once'),
        ({"controller.feedforward": ["sun"]}, "controller.feedforward"),
        ({"controller.feedforward_density_scale": -1.0}, "controller.feedforward_density_scale"),
    ],
)  # fmt: skip
def test_a_bad_feedforward_is_refused_in_one_line(fields, words):
    with pytest.raises(ScenarioError) as err:
        build(Scenario().with_fields(fields))
    assert words in str(err.value) and "\n" not in str(err.value)


def test_the_flag_names_the_forces_or_off(tmp_path):
    from ringmpc.orchestrator.scenario.flag_types import name_list
    from tests.cli_main import ringmpc_in_process

    assert name_list("drag,srp") == ["drag", "srp"] and name_list("off") == []
    bad = ringmpc_in_process("run", "--feedforward", "sun", "--out", str(tmp_path / "a"))
    assert bad.returncode == 2 and not (tmp_path / "a").exists()
    line = "--feedforward (controller.feedforward): each must be one of auto, drag, srp"
    assert line in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
    missing = ringmpc_in_process("run", "--feedforward", "drag", "--out", str(tmp_path / "b"))
    assert missing.returncode == 2 and "drag not in plant.forces" in missing.stderr


@pytest.mark.swarm
@pytest.mark.parametrize("kind", ["dmpc-is", "centmpc", "dmpc-coop"])
def test_the_swarm_cancels_the_modelled_forces_as_the_run_does(tmp_path, kind):
    """Each agent's process (or CentMPC's station) is told the fix and the model by its
    node config, and thrusts as the in-process run does, to the bit."""
    from tests.swarm_equal import swarm_matches_run

    fields = DRAG_RING | {"run.steps": 8, "controller.kind": kind,
                          "plant.forces": ["two-body", "drag", "srp"]}  # fmt: skip
    swarm_matches_run(Scenario().with_fields(fields), tmp_path)
