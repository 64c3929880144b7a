"""Walker shells (plant/shell.py): geometry, sensing per plane, and a shell that flies as
its planes flown one by one."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ringmpc.orchestrator.scenario import Scenario, ScenarioError, build, scenario_from_dict
from ringmpc.orchestrator.sim.results import summarize
from ringmpc.orchestrator.sim.runner import make_plant, run_in_process
from ringmpc.plant.frames import eci_to_cylindrical
from ringmpc.plant.shell import Shell
from tests.swarm_equal import assert_traces_equal

INCLINATION_DEG = 53.0


def shell(planes=3, per_plane=6, phasing=1, gone=(1, 8, 15), kind="dmpc-is", steps=16):
    return scenario_from_dict({
        "orbit": {"inclination_deg": INCLINATION_DEG, "raan_deg": 10.0},
        "ring": {"satellites": planes * per_plane, "deorbit_ids": list(gone), "deorbit": len(gone)},
        "shell": {"planes": planes, "phasing": phasing},
        "controller": {"kind": kind, "neighbors": 2},
        "run": {"steps": steps},
    })  # fmt: skip


def test_walker_geometry_nodes_normals_and_phasing():
    s = shell(planes=4, per_plane=5, phasing=3, gone=())
    plant = make_plant(s)
    r, v = plant.state_eci[:, :3], plant.state_eci[:, 3:]
    radius = build(s).reference.radius_m
    np.testing.assert_allclose(np.linalg.norm(r, axis=1), radius, rtol=1e-12)
    h = np.cross(r, v)
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    inc = np.degrees(np.arccos(h[:, 2]))
    np.testing.assert_allclose(inc, INCLINATION_DEG, atol=1e-9)
    node = np.degrees(np.arctan2(h[:, 0], -h[:, 1]))  # the ascending node's longitude
    planes = np.arange(20) // 5
    expected = 10.0 + 90.0 * planes  # 360 / 4 apart from plane 0's node
    np.testing.assert_allclose(np.angle(np.exp(1j * np.radians(node - expected))), 0, atol=1e-12)
    # argument of latitude: 2 pi k / S in the plane, plus F 2 pi / T per plane
    n_hat = np.column_stack([np.cos(np.radians(node)), np.sin(np.radians(node)), 0 * node])
    u = np.arctan2(np.einsum("ij,ij->i", np.cross(n_hat, r), h), np.einsum("ij,ij->i", n_hat, r))
    slot = 2 * np.pi * (np.arange(20) % 5) / 5 + 2 * np.pi * 3 * planes / 20
    np.testing.assert_allclose(np.angle(np.exp(1j * (u - slot))), 0, atol=1e-12)
    # in its own plane's frame each satellite sits on the chief's circle at that angle
    cyl = plant.cylindrical()
    np.testing.assert_allclose(cyl[:, [0, 2, 3, 5]], 0, atol=1e-6)
    np.testing.assert_allclose(np.angle(np.exp(1j * (cyl[:, 1] - slot))), 0, atol=1e-12)


def test_one_plane_is_the_ring_bit_for_bit():
    ring = Scenario().replace("ring", satellites=10, deorbit_ids=[3]).replace("run", steps=8)
    one = ring.replace("shell", planes=1, phasing=0)
    a, b = run_in_process(ring).traces, run_in_process(one).traces
    np.testing.assert_array_equal(a.eci_m, b.eci_m)
    np.testing.assert_array_equal(a.accel_rtn_m_s2, b.accel_rtn_m_s2)
    assert "shell" not in summarize(run_in_process(one))


def test_sensing_stays_in_the_plane():
    s = shell(planes=4, per_plane=6, gone=(0, 7))
    plant = make_plant(s)
    seen = plant.sensing_from(plant.cylindrical(), per_side=2)
    walker = build(s).shell
    assert set(seen) == set(s.survivor_ids())
    for sat, others in seen.items():
        assert len(others) == 4
        assert set(walker.plane_of(others).tolist()) == {int(walker.plane_of([sat])[0])}


@pytest.mark.parametrize("kind", ["dmpc-is", "centmpc", "fd-mpc"])
def test_a_shell_flies_as_its_planes_flown_alone(kind):
    """Each plane of a shell (nodes 120 deg apart, phased) against that plane flown as a ring
    of its own: same inputs, same in-plane motion, same per-plane metrics."""
    planes, per_plane, phasing, gone = 3, 6, 1, (1, 8, 15)
    s = shell(planes, per_plane, phasing, gone, kind)
    out = run_in_process(s)
    result = summarize(out)
    rows = result["shell"]["per_plane_metrics"]
    walker = build(s).shell
    for j in range(planes):
        local_gone = [g - j * per_plane for g in gone if g // per_plane == j]
        alone = scenario_from_dict({
            "orbit": {"inclination_deg": INCLINATION_DEG, "raan_deg": 10.0 + 120.0 * j},
            "ring": {
                "satellites": per_plane, "deorbit_ids": local_gone, "deorbit": len(local_gone)
            },
            "controller": {"kind": kind, "neighbors": 2},
            "run": {"steps": s.run.steps},
        })  # fmt: skip
        ring = run_in_process(alone)
        cols = [out.traces.ids.index(j * per_plane + i) for i in ring.traces.ids]
        # to 1e-6 of u_max: the frames differ in rounding, and Clarabel's answers move with it
        u_max = build(s).params.u_max_m_s2
        np.testing.assert_allclose(
            out.traces.accel_rtn_m_s2[:, cols], ring.traces.accel_rtn_m_s2, rtol=0,
            atol=1e-6 * u_max,
        )  # fmt: skip
        # the phasing turns the plane's angles by a constant; nothing else differs
        offset = 2 * np.pi * phasing * j / walker.satellites
        d_theta = np.angle(
            np.exp(1j * (out.traces.cyl[:, cols, 1] - offset - ring.traces.cyl[..., 1]))
        )
        assert np.max(np.abs(d_theta)) < 1e-9
        np.testing.assert_allclose(out.traces.cyl[:, cols, 0], ring.traces.cyl[..., 0], atol=1e-4)
        mine = summarize(ring)
        assert rows[j]["position_error_km"]["mean"] == pytest.approx(
            mine["position_error_km"]["mean"], rel=1e-6
        )
        assert rows[j]["delta_v_m_s"] == pytest.approx(mine["delta_v_m_s"], rel=1e-9)
        assert rows[j]["survivors"] == per_plane - len(local_gone)
    # the shell's figures are its satellites' (each against its own plane's ring)
    assert result["delta_v_m_s"] == pytest.approx(sum(r["delta_v_m_s"] for r in rows), rel=1e-12)
    assert result["position_error_km"]["max"] == max(r["position_error_km"]["max"] for r in rows)


def test_per_plane_failures_take_the_same_count_from_every_plane():
    s = scenario_from_dict({
        "ring": {"satellites": 60, "deorbit": 2, "seed": 4},
        "shell": {"planes": 5, "failures": "per-plane"},
    })  # fmt: skip
    gone = s.deorbited_ids()
    assert sorted(np.bincount(np.asarray(gone) // 12, minlength=5).tolist()) == [2] * 5
    assert gone == s.deorbited_ids(), "seeded"
    other = s.replace("ring", seed=5).deorbited_ids()
    assert other != gone
    drawn = s.replace("shell", failures="shell").deorbited_ids()
    assert len(drawn) == 2


def test_the_shell_is_in_the_result_and_the_history():
    s = shell(steps=30)
    result = summarize(run_in_process(s))
    sec = result["shell"]
    assert sec["walker"] == "53: 18/3/1" and sec["planes"] == 3 and sec["per_plane"] == 6
    history = result["position_error_history_km"]
    assert history["steps"] == [0, 25, 30]
    assert history["mean"][-1] == pytest.approx(result["position_error_km"]["mean"], rel=1e-12)
    assert history["mean"][-1] < history["mean"][0], "every plane re-spaces"


@pytest.mark.parametrize(
    ("section", "values", "message"),
    [
        ("shell", {"planes": 7}, "shell.planes: must divide ring.satellites (40), got 7"),
        ("shell", {"planes": 4, "phasing": 4}, "shell.phasing: must lie in 0..3"),
        ("shell", {"planes": 20}, "shell.planes: each plane needs at least 3 satellites"),
        ("shell", {"failures": "some"}, "shell.failures: must be one of shell, per-plane"),
        ("shell", {"raan_spread_deg": 400.0}, "shell.raan_spread_deg: must lie in"),
    ],
)
def test_bad_shells_are_refused_naming_the_field(section, values, message):
    with pytest.raises(ScenarioError, match=f"^{message.replace('(', '.').replace(')', '.')}"):
        scenario_from_dict({section: values})


def test_a_plane_too_small_for_the_neighbor_count_is_refused():
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict({
            "ring": {"satellites": 12, "deorbit_ids": [0, 1]},
            "shell": {"planes": 3},
            "controller": {"neighbors": 2},
        })  # fmt: skip
    assert str(err.value) == (
        "controller.neighbors: must be less than the 2 surviving satellites of the smallest "
        "plane, got 2"
    )
    with pytest.raises(ScenarioError, match="ring.deorbit: must leave at least 2 of each"):
        scenario_from_dict({
            "ring": {"satellites": 12, "deorbit": 3},
            "shell": {"planes": 3, "failures": "per-plane"},
        })  # fmt: skip


def test_shell_plane_orbits_turn_only_the_node():
    ref = build(Scenario()).reference
    w = Shell(12, 3, 1, math.pi)
    orbits = w.plane_orbits(ref)
    assert [o.raan_rad for o in orbits] == pytest.approx([0.0, math.pi / 3, 2 * math.pi / 3])
    assert {o.radius_m for o in orbits} == {ref.radius_m}
    state = make_plant(Scenario()).state_eci
    np.testing.assert_array_equal(
        eci_to_cylindrical(state, 0.0, orbits[0]), make_plant(Scenario()).cylindrical()
    )


@pytest.mark.swarm
def test_a_shell_swarm_equals_the_in_process_run(tmp_path):
    """Real processes over a real router: one agent per satellite of every plane."""
    from ringmpc.orchestrator.swarm.supervisor import SwarmOptions, run_swarm
    from tests.test_swarm import kill_all, processes_with

    s = shell(planes=3, per_plane=4, phasing=1, gone=(1, 6), steps=12)
    expected = run_in_process(s)
    result = run_swarm(s, tmp_path / "swarm", SwarmOptions(viewer="none"))
    try:
        assert result["complete"] is True
        assert_traces_equal(tmp_path / "swarm", expected.traces)
        rows = result["shell"]["per_plane_metrics"]
        assert [r["survivors"] for r in rows] == [3, 3, 4]
        assert result["position_error_km"] == summarize(expected)["position_error_km"]
    finally:
        kill_all(processes_with(result["messaging"]["run_id"]))
    assert not processes_with(result["messaging"]["run_id"])
