"""The high-fidelity plant (plant/forces.py, plant/force_kernels.py): every force against
brahe's own function at states no one tuned, the whole plant against brahe's propagator, and
the analytic limits (J2's nodal regression, drag's decay rate, the zonal chief)."""

from __future__ import annotations

import math

import brahe
import numpy as np
import pytest

from ringmpc.orchestrator.scenario import Scenario, ScenarioError, build, scenario_from_dict
from ringmpc.orchestrator.sim.runner import make_plant, run_in_process
from ringmpc.orchestrator.swarm.supervisor import SwarmOptions, run_swarm
from ringmpc.plant.dynamics import propagate
from ringmpc.plant.forces import (
    ForceModel,
    Perturbations,
    Spacecraft,
    brahe_constants,
    illumination,
    zonal_chief_rates,
)  # fmt: skip
from ringmpc.plant.forces_library import LibraryPerturbations
from ringmpc.plant.spec import IntegratorSettings
from tests.cli_main import ringmpc_in_process as ringmpc
from tests.swarm_equal import assert_traces_equal
from tests.test_bad_input import assert_refused
from tests.test_swarm import kill_all, processes_with

EPOCH = "2024-03-20T12:00:00Z"
ALL = ("two-body", "zonal", "drag", "srp", "sun", "moon")
K = brahe_constants()


def random_leo(rng, count: int):
    """Positions over the whole sphere at 150..950 km, velocities of circular speed in random
    directions normal to r (retrograde and polar included)."""
    r = rng.normal(size=(count, 3))
    r *= (rng.uniform(150e3, 950e3, count) + K.r_earth_m)[:, None] / np.linalg.norm(r, axis=1)[
        :, None
    ]
    v = np.cross(r, rng.normal(size=(count, 3)))
    v *= (np.sqrt(K.gm_earth / np.linalg.norm(r, axis=1)) / np.linalg.norm(v, axis=1))[:, None]
    return r, v


def random_craft(rng, count: int) -> Spacecraft:
    base = (200.0, 1.0, 2.2, 1.0, 1.3)
    return Spacecraft(*(tuple(b * rng.uniform(0.3, 3.0, count)) for b in base))


def relative_error(ours: np.ndarray, theirs: np.ndarray) -> float:
    scale = np.maximum(np.linalg.norm(theirs, axis=1), 1e-300)
    return float(np.max(np.linalg.norm(ours - theirs, axis=1) / scale))


@pytest.mark.parametrize(
    "forces, density, shadow, tolerance",
    [
        (("j2",), "harris-priester", "conical", 1e-9),
        (("zonal",), "harris-priester", "conical", 1e-9),
        (("drag",), "harris-priester", "conical", 1e-12),
        (("drag",), "exponential", "conical", 1e-12),
        (("srp",), "harris-priester", "conical", 1e-12),
        (("srp",), "harris-priester", "cylindrical", 1e-12),
        (("sun",), "harris-priester", "conical", 1e-9),  # the indirect term cancels 6 digits
        (("moon",), "harris-priester", "conical", 1e-9),
    ],
)
def test_each_compiled_force_equals_brahes_own_function(rng, forces, density, shadow, tolerance):
    r, v = random_leo(rng, 64)
    craft = random_craft(rng, 64)
    model = ForceModel(forces=forces, density=density, shadow=shadow, epoch_utc=EPOCH)
    t_s = float(rng.uniform(0.0, 30 * 86400.0))
    ours = Perturbations(model, craft, K.gm_earth).accel(t_s, r, v)
    theirs = LibraryPerturbations(model, craft, K.gm_earth).accel(t_s, r, v)
    assert np.mean(np.linalg.norm(theirs, axis=1) > 0) > 0.5  # most feel it (SRP: shadow)
    assert relative_error(ours, theirs) <= tolerance


def test_zonal_gravity_with_the_point_mass_is_brahes_field_to_1e_9(rng):
    r, _ = random_leo(rng, 200)
    for degree in range(2, 7):
        model = ForceModel(forces=("zonal",), zonal_degree=degree)
        ours = Perturbations(model, random_craft(rng, 200), K.gm_earth).accel(0.0, r, r)
        ours -= K.gm_earth * r / np.linalg.norm(r, axis=1)[:, None] ** 3
        theirs = np.array([brahe.accel_earth_zonal_gravity(x, degree) for x in r])
        assert relative_error(ours, theirs) <= 1e-9


def test_harris_priester_density_is_brahes_at_the_same_inputs(rng):
    from ringmpc.plant.forces import harris_priester_density

    r, _ = random_leo(rng, 300)
    r_sun = np.asarray(brahe.sun_position(brahe.Epoch(EPOCH) + float(rng.uniform(0, 3e7))))
    ours = harris_priester_density(r, r_sun, K)
    theirs = np.array([brahe.density_harris_priester(x, r_sun) for x in r])
    np.testing.assert_allclose(ours, theirs, rtol=1e-10, atol=0.0)
    outside = np.array([[K.r_earth_m + 1.2e6, 0.0, 0.0], [K.r_earth_m + 50e3, 0.0, 0.0]])
    assert np.all(harris_priester_density(outside, r_sun, K) == 0.0)


def test_the_geodetic_height_is_brahes_to_a_micrometre(rng):
    from ringmpc.plant.forces import geodetic_height_m

    r, _ = random_leo(rng, 500)
    r[:3] = [[0.0, 0.0, K.r_earth_m], [0.0, 0.0, -7e6], [7e6, 0.0, 0.0]]  # poles, equator
    theirs = [brahe.position_ecef_to_geodetic(x, brahe.AngleFormat.RADIANS)[2] for x in r]
    np.testing.assert_allclose(geodetic_height_m(r, K), theirs, rtol=0.0, atol=1e-6)


def shadow_edge_states(r_sun: np.ndarray, count: int) -> np.ndarray:
    """Points behind the Earth whose distance from the Sun line sweeps across the umbra, the
    penumbra and full light (the cone edge lies a few km outside Earth's radius at LEO)."""
    e = r_sun / np.linalg.norm(r_sun)
    side = np.cross(e, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    across = np.linspace(K.r_earth_m - 60e3, K.r_earth_m + 60e3, count)
    along = -np.sqrt((K.r_earth_m + 500e3) ** 2 - across**2)
    return along[:, None] * e + across[:, None] * side


@pytest.mark.parametrize("shadow", ["conical", "cylindrical"])
def test_the_shadow_matches_brahe_through_umbra_penumbra_and_light(shadow):
    r_sun = np.asarray(brahe.sun_position(brahe.Epoch(EPOCH)))
    r = shadow_edge_states(r_sun, 401)
    ours = illumination(r, r_sun, shadow, K)
    fn = brahe.eclipse_conical if shadow == "conical" else brahe.eclipse_cylindrical
    theirs = np.array([fn(x, r_sun) for x in r])
    # the penumbra's area formula amplifies a last-bit difference in the angles ~1e7 times
    np.testing.assert_allclose(ours, theirs, rtol=0.0, atol=1e-8)
    assert ours[0] == 0.0 and ours[-1] == 1.0
    if shadow == "conical":
        assert np.sum((ours > 0.0) & (ours < 1.0)) > 10  # the penumbra was crossed


def brahe_propagator(x0, craft_row, forces: ForceModel):
    """brahe's own propagator with the same forces, its pole the ECI z axis."""
    brahe.set_global_eop_provider_from_static_provider(brahe.StaticEOPProvider.from_zero())
    low = brahe.EphemerisSource.LowPrecision
    index = brahe.ParameterSource.parameter_index
    drag_model = {"harris-priester": brahe.AtmosphericModel.HARRIS_PRIESTER}[forces.density]
    config = brahe.ForceModelConfig(
        gravity=brahe.GravityConfiguration.earth_zonal(brahe.ZonalHarmonicsDegree.J6),
        drag=brahe.DragConfiguration(model=drag_model, area=index(1), cd=index(2)),
        srp=brahe.SolarRadiationPressureConfiguration(
            area=index(3), cr=index(4), eclipse_model=brahe.EclipseModel.CONICAL
        )
        if "srp" in forces.forces
        else None,
        third_body=[
            brahe.ThirdBodyConfiguration(brahe.ThirdBody.SUN, ephemeris_source=low),
            brahe.ThirdBodyConfiguration(brahe.ThirdBody.MOON, ephemeris_source=low),
        ],
        mass=index(0),
        frame_transform=brahe.FrameTransformationModel.EARTH_ROTATION_ONLY,
    )
    epoch = brahe.Epoch(forces.epoch_utc)
    # not high_precision(): its RKN1210 assumes forces free of velocity, and drag is not
    # (1 m off after one orbit here, where RKF78 and DP54 agree with us to 0.1 mm)
    tight = brahe.NumericalPropagationConfig.with_method(brahe.IntegrationMethod.RKF78)
    tight = tight.with_abs_tol(1e-9).with_rel_tol(1e-13)
    return epoch, brahe.NumericalOrbitPropagator(epoch, x0, tight, config, craft_row)


@pytest.mark.parametrize("inclination_deg", [28.5, 97.4])
@pytest.mark.parametrize(
    "names, limit_m",
    [
        # measured 0.12-0.14 mm at every tolerance from 1e-12 / 1e-8 to 1e-13 / 1e-10
        (tuple(f for f in ALL if f != "srp"), 1e-3),
        # measured 1-30 mm, not shrinking with the tolerance: the shadow's edges switch SRP
        # within seconds and each integrator steps over them its own way
        (ALL, 0.05),
    ],
    ids=["without-srp", "every-force"],
)
def test_the_whole_plant_follows_brahes_propagator_over_one_orbit(inclination_deg, names, limit_m):
    forces = ForceModel(forces=names, epoch_utc=EPOCH)
    craft = Spacecraft((150.0,), (2.0,), (2.3,), (3.0,), (1.5,))  # large A/m: drag and SRP show
    radius = K.r_earth_m + 420e3
    inc = math.radians(inclination_deg)
    speed = math.sqrt(K.gm_earth / radius)
    x0 = np.array([radius, 0.0, 0.0, 0.0, speed * math.cos(inc), speed * math.sin(inc)])
    period = 2 * math.pi * math.sqrt(radius**3 / K.gm_earth)
    epoch, prop = brahe_propagator(x0, np.array([150.0, 2.0, 2.3, 3.0, 1.5]), forces)
    prop.propagate_to(epoch + period)
    theirs = np.asarray(prop.current_state())
    pert = Perturbations(forces, craft, K.gm_earth)
    tight = IntegratorSettings("DOP853", 1e-13, 1e-9)
    ours, t_s = x0[None, :], 0.0
    for _ in range(16):  # sampling steps, as the plant takes them
        ours, _ = propagate(ours, period / 16, K.gm_earth, None, tight, pert.accel, t_s)
        t_s += period / 16
    kepler, _ = propagate(x0[None, :], period, K.gm_earth, None, tight)
    assert np.linalg.norm(kepler[0, :3] - theirs[:3]) > 10e3  # the forces moved it by km
    assert np.linalg.norm(ours[0, :3] - theirs[:3]) < limit_m
    assert np.linalg.norm(ours[0, 3:] - theirs[3:]) < limit_m * 2e-3  # m/s, ~ position / 500 s


def test_j2_turns_an_inclined_orbits_node_at_the_analytic_rate():
    s = scenario_from_dict(
        {"plant": {"forces": ["j2"], "chief": "keplerian"}, "orbit": {"inclination_deg": 53.0}}
    ).replace("ring", satellites=4, deorbit=0)
    plant = make_plant(s)
    node = []
    for _ in range(244):  # one day
        h = np.cross(plant.state_eci[0, :3], plant.state_eci[0, 3:])
        node.append(math.atan2(h[0], -h[1]))
        plant.advance(np.zeros((4, 3)))
    t = np.arange(len(node)) * s.controller.dt_s
    measured = np.polyfit(t, np.unwrap(node), 1)[0]
    _, analytic = zonal_chief_rates(
        build(s).reference.radius_m, math.radians(53.0), s.orbit.mu_m3_s2, 2, K
    )
    assert measured == pytest.approx(analytic, rel=0.01)  # first order in J2


def test_drag_lowers_a_circular_orbit_at_the_analytic_rate():
    """da/dt = -rho B sqrt(mu a) (v_rel / v)^2 for an equatorial circle in an exponential
    atmosphere that turns with the Earth (B = Cd A / m)."""
    model = ForceModel(forces=("drag",), density="exponential", exp_base_altitude_m=300e3,
                       exp_density_kg_m3=2e-11, exp_scale_height_m=50e3)  # fmt: skip
    craft = Spacecraft((10.0,), (5.0,), (2.2,), (1.0,), (1.0,))
    a0 = K.r_earth_m + 300e3
    v0 = math.sqrt(K.gm_earth / a0)
    x = np.array([[a0, 0.0, 0.0, 0.0, v0, 0.0]])
    pert = Perturbations(model, craft, K.gm_earth)
    out, _ = propagate(x, 600.0, K.gm_earth, None, IntegratorSettings(), pert.accel)
    r, v = out[0, :3], out[0, 3:]
    a1 = 1.0 / (2.0 / np.linalg.norm(r) - v @ v / K.gm_earth)
    ballistic = 2.2 * 5.0 / 10.0
    relative_wind = (v0 - K.omega_earth_rad_s * a0) / v0
    analytic = -2e-11 * ballistic * math.sqrt(K.gm_earth * a0) * relative_wind**2
    assert (a1 - a0) / 600.0 == pytest.approx(analytic, rel=0.01)  # 0.6 km: rho +0.6 %


@pytest.mark.parametrize("inclination_deg", [0.0, 28.5, 53.0, 97.4])
def test_the_zonal_chief_rate_is_schweighart_sedwicks_for_j2(inclination_deg):
    radius, mu = K.r_earth_m + 500e3, K.gm_earth
    inc = math.radians(inclination_deg)
    rate, node = zonal_chief_rates(radius, inc, mu, 2, K)
    s = 3 * K.j[0] * K.r_earth_m**2 / (8 * radius**2) * (1 + 3 * math.cos(2 * inc))
    assert rate + node * math.cos(inc) == pytest.approx(
        math.sqrt(mu / radius**3) * math.sqrt(1 + s), rel=1e-12
    )


@pytest.mark.parametrize("forces", [["j2"], ["zonal"]])
def test_an_equatorial_ring_stays_in_its_slots_with_the_zonal_chief(forces):
    """Equatorial ring, no thrust, three orbits: on its chief's circle to the metre (J3 and J5
    push it off the equator by tens of metres); with a Keplerian chief it drifts by tens of km."""
    for chief, limit_m in (("auto", 1.0), ("keplerian", None)):
        s = scenario_from_dict({"plant": {"forces": forces, "chief": chief}})
        s = s.replace("ring", satellites=4, deorbit=0)
        plant = make_plant(s)
        start = plant.cylindrical()
        for _ in range(48):
            plant.advance(np.zeros((4, 3)))
        moved = plant.cylindrical() - start
        along_m = np.abs(np.angle(np.exp(1j * moved[:, 1]))) * plant.ref.radius_m
        radial_m = np.abs(moved[:, 0])
        if limit_m is None:
            assert along_m.max() > 10e3
        else:
            assert along_m.max() < limit_m and radial_m.max() < limit_m


def test_the_ballistic_spread_is_seeded_and_independent_of_the_survivors():
    base = {"plant": {"forces": ["drag"], "ballistic_spread": 0.2}}
    a = build(scenario_from_dict(base)).craft
    b = build(scenario_from_dict(base)).craft
    assert a == b and np.std(a.drag_area_m2) > 0.05
    other = scenario_from_dict(base | {"ring": {"deorbit_ids": [0, 1, 2, 3, 4]}})
    by_id = dict(zip(Scenario().survivor_ids(), a.drag_area_m2, strict=True))
    for sat, area in zip(other.survivor_ids(), build(other).craft.drag_area_m2, strict=True):
        if sat in by_id:
            assert area == by_id[sat]
    rows = base | {"plant": base["plant"] | {"spacecraft": [[6, 50.0, 3.0, 2.0, 2.0, 1.1]]}}
    craft = build(scenario_from_dict(rows)).craft
    row = scenario_from_dict(rows).survivor_ids().index(6)
    assert (craft.mass_kg[row], craft.drag_area_m2[row], craft.reflectivity[row]) == (50, 3, 1.1)


def test_two_body_alone_builds_no_perturbation_and_the_default_plant_is_unchanged():
    plant = make_plant(Scenario())
    assert plant.perturb is None
    explicit = make_plant(scenario_from_dict({"plant": {"forces": ["two-body"]}}))
    assert explicit.perturb is None
    np.testing.assert_array_equal(plant.state_eci, explicit.state_eci)


def short(forces, **plant) -> Scenario:
    s = scenario_from_dict({"plant": {"forces": forces, **plant}})
    return s.replace("ring", satellites=8, deorbit_ids=[2, 5], deorbit=2).replace("run", steps=12)


def test_the_brahe_backend_flies_the_same_ring_as_the_compiled_one():
    fast = run_in_process(short(list(ALL), ballistic_spread=0.2))
    slow = run_in_process(short(list(ALL), ballistic_spread=0.2, backend="brahe"))
    np.testing.assert_allclose(slow.traces.eci_m, fast.traces.eci_m, rtol=0, atol=1e-3)


@pytest.mark.swarm
def test_the_swarm_with_every_force_equals_the_in_process_run(tmp_path):
    scenario = short(list(ALL), ballistic_spread=0.2)
    expected = run_in_process(scenario)
    result = run_swarm(scenario, tmp_path / "swarm", SwarmOptions(viewer="none"))
    kill_all(processes_with(result["messaging"]["run_id"]))
    assert result["complete"] is True
    assert_traces_equal(tmp_path / "swarm", expected.traces)


@pytest.mark.parametrize(
    "plant, named",
    [
        ({"forces": ["j2", "gravity"]}, "plant.forces"),
        ({"forces": ["j2", "zonal"]}, "plant.forces"),
        ({"zonal_degree": 9}, "plant.zonal_degree"),
        ({"density": "nrlmsise"}, "plant.density"),
        ({"shadow": "dual-cone"}, "plant.shadow"),
        ({"backend": "orekit"}, "plant.backend"),
        ({"epoch_utc": "20 March 2024"}, "plant.epoch_utc"),
        ({"drag_area_m2": 0.0}, "plant.drag_area_m2"),
        ({"ballistic_spread": 2.0}, "plant.ballistic_spread"),
        ({"spacecraft": [[99, 1, 1, 1, 1, 1]]}, "plant.spacecraft"),
    ],
)
def test_a_bad_force_setting_is_refused_naming_it(plant, named):
    with pytest.raises(ScenarioError, match=named.replace(".", r"\.")) as err:
        scenario_from_dict({"plant": plant})
    assert "\n" not in str(err.value)


def test_the_zonal_chief_with_a_chief_period_is_refused_and_the_cli_says_so(tmp_path):
    bad = tmp_path / "both.toml"
    bad.write_text('[plant]\nforces = ["j2"]\n[conventions]\nchief_period_s = 5680.0\n')
    out = tmp_path / "out"
    assert_refused(
        ringmpc("run", "--scenario", str(bad), "--out", str(out)),
        "conventions.chief_period_s",
        out,
    )


@pytest.mark.parametrize("inclination_deg", [53.0, 97.4])
def test_an_inclined_ring_stays_near_its_slots_with_the_mean_orbit_chief(inclination_deg):
    """Six orbits without thrust: the short-periodic J2 motion (about 1 km in radius, 2 km out
    of plane at 53 deg) and the first-order map's slow drift stay within a few km; held to a
    Keplerian circle instead, the same ring is hundreds of km off."""
    spread = {}
    for chief in ("auto", "keplerian"):
        s = scenario_from_dict(
            {
                "plant": {"forces": ["j2"], "chief": chief},
                "orbit": {"inclination_deg": inclination_deg},
            }
        ).replace("ring", satellites=8, deorbit=0)
        plant = make_plant(s)
        slots = 2 * np.pi * np.arange(8) / 8
        along, radial = [], []
        for _ in range(97):
            c = plant.cylindrical()
            along.append(np.angle(np.exp(1j * (c[:, 1] - slots))) * plant.ref.radius_m)
            radial.append(c[:, 0])
            plant.advance(np.zeros((8, 3)))
        spread[chief] = np.abs(along).max()
        if chief == "auto":
            assert abs(np.mean(radial[:96])) < 20.0  # m: the mean orbit's mean radius is R
    assert spread["auto"] < 5e3 and spread["keplerian"] > 100e3


def test_the_mean_orbit_chief_turns_at_the_first_order_j2_rates():
    from ringmpc.plant.chief import zonal_mean_chief

    radius, inc = K.r_earth_m + 500e3, math.radians(53.0)
    _, rate, node = zonal_mean_chief(radius, inc, K.gm_earth, 2)
    rate_1, node_1 = zonal_chief_rates(radius, inc, K.gm_earth, 2, K)
    assert rate == pytest.approx(rate_1, rel=1e-5) and node == pytest.approx(node_1, rel=0.01)


def test_the_mean_orbit_start_is_symmetric_in_the_mean_anomaly():
    """brahe 1.8 maps mean anomalies in (pi, 2 pi) to a node 0.3 deg off; ours wraps them."""
    from ringmpc.plant.chief import mean_orbit_states

    radius, inc = K.r_earth_m + 500e3, math.radians(53.0)
    x = mean_orbit_states(radius, inc, 0.0, [0.785, 2 * math.pi - 0.785], K.gm_earth)
    nodes = [math.atan2(h[0], -h[1]) for h in np.cross(x[:, :3], x[:, 3:])]
    assert nodes[0] == pytest.approx(-nodes[1], abs=1e-9)  # the short-periodic node is odd in u


def test_schweighart_sedwick_predicts_the_j2_plant_better_than_hcw():
    """A satellite 300 m below its slot, swinging and drifting, free, on the equator under
    J2..J6 (zonal chief): the model's one-orbit prediction against the plant's truth. HCW
    misses J2's radial pull."""
    from ringmpc.agents.model import discrete_hcw
    from ringmpc.plant.frames import cylindrical_to_eci
    from ringmpc.plant.world import Plant

    errors = {}
    for model in ("hcw", "schweighart-sedwick"):
        s = scenario_from_dict({"plant": {"forces": ["zonal"]}, "controller": {"model": model}})
        run = build(s)
        p, ref = run.params, run.reference
        x0 = np.array([-300.0, 0.0, 0.0, 0.3, 0.0, 0.0])  # drifting and swinging
        integrator = IntegratorSettings(**run.world.integrator)
        plant = Plant(ref, p.dt_s, [0], cylindrical_to_eci(x0[None, :], 0.0, ref), integrator,
                      make_plant(run).perturb)  # fmt: skip
        a, _ = discrete_hcw(p.radius_m, p.mean_motion_rad_s, p.dt_s, p.radial_stiffness_s2)
        x = x0.copy()
        for _ in range(16):
            plant.advance(np.zeros((1, 3)))
            x = a @ x
        truth = plant.cylindrical()[0]
        errors[model] = (abs(x[0] - truth[0]), abs(x[1] - truth[1]) * ref.radius_m)
    hcw, ss = errors["hcw"], errors["schweighart-sedwick"]
    # measured: radial 0.44 vs 1.9 m (the rest is second order), along track 2.3 vs 56 m
    assert ss[0] < hcw[0] / 3 and ss[1] < hcw[1] / 10, errors


def test_schweighart_sedwick_is_hcw_without_zonal_terms():
    plain = scenario_from_dict({"controller": {"model": "schweighart-sedwick"}})
    assert build(plain).params == build(Scenario()).params
