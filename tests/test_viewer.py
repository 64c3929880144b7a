"""Rerun recordings: read back with rerun.chunk.RrdReader and checked against the traces."""

from __future__ import annotations

import os
from collections import defaultdict
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from rerun.chunk import RrdReader

from ringmpc.messages.links import NO_FAULTS
from ringmpc.messages.schemas import Truth
from ringmpc.orchestrator.sim.results import read_traces
from ringmpc.orchestrator.viewer.node import ViewerNode
from tests.cli_main import ringmpc_in_process

ROOT = Path(__file__).resolve().parents[1]
EXPECTED_ENTITIES = {
    "/world/earth", "/world/reference_orbit", "/world/deorbited", "/world/satellites",
    "/ring/satellites", "/ring/setpoints", "/ring/deorbited",
    "/series/angle_error_setpoint_deg", "/series/angle_error_equal_deg", "/series/rho_km",
    "/series/thrust_mm_s2", "/stats/qp_ms", "/stats/fallbacks", "/stats/deadline_misses",
    "/world/plans",
}  # fmt: skip
FLAGS = ["--sats", "8", "--deorbit-ids", "2,5", "--steps", "6", "--controller", "dmpc-is"]


def ringmpc(*args, env=None):
    return ringmpc_in_process(*args, cwd=ROOT, env=env)


def read_recording(path: Path) -> dict[str, dict]:
    """entity path -> {rows, static, steps, columns: {name: values}}."""
    out: dict[str, dict] = defaultdict(
        lambda: {"rows": 0, "steps": [], "columns": defaultdict(list)}
    )
    for chunk in RrdReader(str(path)).stream():
        entity = out[str(chunk.entity_path)]
        entity["rows"] += chunk.num_rows
        entity["static"] = chunk.is_static
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            column = batch.column(name)
            timeline = name in ("step", "sim_time", "log_time") or "RowId" in name
            values = list(column.to_numpy(zero_copy_only=False)) if timeline else column.to_pylist()
            if name == "step":
                entity["steps"] += [int(v) for v in values]
            entity["columns"][name] += values
    return out


def positions_by_step(entity: dict) -> dict[int, np.ndarray]:
    col = next(n for n in entity["columns"] if n.endswith("positions"))
    return {s: np.array(p) for s, p in zip(entity["steps"], entity["columns"][col], strict=True)}


def check_against_traces(recording: Path, traces_csv: Path, steps: int) -> dict:
    rec = read_recording(recording)
    assert EXPECTED_ENTITIES <= set(rec), sorted(EXPECTED_ENTITIES - set(rec))
    sats = rec["/world/satellites"]
    assert sorted(sats["steps"]) == list(range(steps + 1)), sorted(sats["steps"])
    assert sats["rows"] == steps + 1
    tr = read_traces(traces_csv)
    for step, pos_km in positions_by_step(sats).items():
        rows = tr["step"] == step
        expected = np.column_stack([tr["x_eci_m"], tr["y_eci_m"], tr["z_eci_m"]])[rows] / 1e3
        np.testing.assert_allclose(pos_km, expected, rtol=0, atol=2e-3)  # float32 at 7000 km
    assert rec["/world/earth"]["static"] and rec["/world/deorbited"]["static"]
    assert rec["/stats/qp_ms"]["rows"] == steps
    # the thrust logged per step is the one the plant applied (the swarm's viewer reads it
    # from the next step's truth, the run's from its traces)
    thrust = rec["/series/thrust_mm_s2"]
    assert sorted(thrust["steps"]) == list(range(steps))
    accel = np.column_stack([tr["a_rho_m_s2"], tr["a_t_m_s2"], tr["a_z_m_s2"]])
    for step, row in zip(thrust["steps"], thrust["columns"]["Scalars:scalars"], strict=True):
        expected = np.linalg.norm(accel[tr["step"] == step], axis=1) * 1e3
        np.testing.assert_allclose(row, expected, rtol=1e-12, atol=0)
    misses = rec["/stats/deadline_misses"]["columns"]["Scalars:scalars"]
    assert misses == [[0.0]] * steps
    plans = rec["/world/plans"]
    assert plans["rows"] == steps, "the DMPC-IS plans, one row per step"
    strips = next(n for n in plans["columns"] if n.endswith("strips"))
    assert all(len(row) == 6 for row in plans["columns"][strips]), "a strip per satellite"
    assert {"step", "sim_time"} <= set(sats["columns"])
    sim_time = sats["columns"]["sim_time"][sats["steps"].index(2)]
    assert sim_time == np.timedelta64(710, "s"), "sim_time = step * Ts on every process"
    return rec


def test_run_recording_matches_the_traces(tmp_path):
    proc = ringmpc("run", *FLAGS, "--viewer", "save", "--out", str(tmp_path / "run"))
    assert proc.returncode == 0, proc.stderr
    check_against_traces(tmp_path / "run" / "recording.rrd", tmp_path / "run" / "traces.csv", 6)


@pytest.mark.swarm
def test_swarm_recording_matches_the_traces_and_the_run(tmp_path):
    proc = ringmpc("swarm", *FLAGS, "--out", str(tmp_path / "swarm"))
    assert proc.returncode == 0, proc.stderr
    rec = check_against_traces(
        tmp_path / "swarm" / "recording.rrd", tmp_path / "swarm" / "traces.csv", 6
    )
    assert rec["/stats/deadline_misses"]["rows"] == 6
    assert ringmpc("run", *FLAGS, "--out", str(tmp_path / "run")).returncode == 0
    swarm = read_traces(tmp_path / "swarm" / "traces.csv")
    run = read_traces(tmp_path / "run" / "traces.csv")
    np.testing.assert_array_equal(swarm["x_eci_m"], run["x_eci_m"])


def test_spawn_on_a_headless_machine_says_so_and_still_records(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    proc = ringmpc("run", *FLAGS, "--viewer", "spawn", "--out", str(tmp_path / "run"), env=env)
    assert proc.returncode == 0, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if "display" in line]
    assert len(lines) == 1 and "ringmpc view" in lines[0]
    assert (tmp_path / "run" / "recording.rrd").stat().st_size > 10_000


def test_view_explains_what_is_missing(tmp_path):
    proc = ringmpc("view", str(tmp_path))
    assert proc.returncode == 2 and "no recording" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("mode", ["nonsense", ""])
def test_bad_viewer_mode_is_a_one_line_error(tmp_path, mode):
    proc = ringmpc("run", "--viewer", mode, "--out", str(tmp_path / "x"))
    assert proc.returncode == 2 and "--viewer" in proc.stderr
    assert not (tmp_path / "x").exists()


@pytest.mark.swarm
def test_a_satellite_deorbited_mid_run_leaves_the_recorded_ring(tmp_path):
    out = tmp_path / "swarm"
    flags = ["--sats", "8", "--deorbit-ids", "2", "--steps", "8", "--deorbit-at", "4@5"]
    proc = ringmpc("swarm", *flags, "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    rec = read_recording(out / "recording.rrd")
    points = positions_by_step(rec["/world/satellites"])
    assert all(len(points[k]) == 7 for k in range(5)) and all(
        len(points[k]) == 6 for k in range(5, 9)
    ), {k: len(v) for k, v in points.items()}
    labels = rec["/world/satellites"]["columns"]
    text = next(n for n in labels if n.endswith("labels"))
    steps = rec["/world/satellites"]["steps"]
    assert "4" in labels[text][steps.index(4)] and "4" not in labels[text][steps.index(5)]


def test_a_shell_recording_draws_every_plane_and_each_plan_in_its_own_plane(tmp_path):
    shell = tmp_path / "shell.toml"
    shell.write_text(
        "[orbit]\ninclination_deg = 53.0\n[ring]\nsatellites = 12\ndeorbit_ids = [1, 6]\n"
        '[shell]\nplanes = 3\nphasing = 1\n[controller]\nkind = "dmpc-is"\n[run]\nsteps = 4\n'
    )
    proc = ringmpc(
        "run", "--scenario", str(shell), "--viewer", "save", "--out", str(tmp_path / "r")
    )
    assert proc.returncode == 0, proc.stderr
    rec = read_recording(tmp_path / "r" / "recording.rrd")
    orbits = rec["/world/reference_orbit"]
    strips = next(n for n in orbits["columns"] if n.endswith("strips"))
    planes = [np.array(s) for s in orbits["columns"][strips][0]]
    assert len(planes) == 3, "one circle per plane"
    normals = []
    for circle in planes:
        n = np.cross(circle[0], circle[90])
        normals.append(n / np.linalg.norm(n))
    # the deorbited satellites are marked on their own plane's circle
    gone = next(n for n in rec["/world/deorbited"]["columns"] if n.endswith("positions"))
    for sat, pos in zip((1, 6), rec["/world/deorbited"]["columns"][gone][0], strict=True):
        assert abs(np.dot(normals[sat // 4], pos)) < 1e-3 * np.linalg.norm(pos)
        assert abs(np.dot(normals[(sat // 4 + 1) % 3], pos)) > 0.1 * np.linalg.norm(pos)
    # a plan's first point is the satellite one step later, give or take HCW's error
    tr = read_traces(tmp_path / "r" / "traces.csv")
    plans = rec["/world/plans"]
    col = next(n for n in plans["columns"] if n.endswith("strips"))
    for step, strips_k in zip(plans["steps"], plans["columns"][col], strict=True):
        rows = tr["step"] == step + 1
        truth = np.column_stack([tr["x_eci_m"], tr["y_eci_m"], tr["z_eci_m"]])[rows] / 1e3
        first = np.array([s[0] for s in strips_k])
        assert np.max(np.linalg.norm(first - truth, axis=1)) < 1.0, step  # km


def test_the_viewer_refuses_a_truth_whose_applied_commands_name_an_unknown_satellite():
    """A truth is checked whole: its applied ids too (a bad one would index no row)."""
    node = ViewerNode(None, "r1", SimpleNamespace(ids=[0, 1, 2], faults=NO_FAULTS), steps=10)
    rows = np.zeros((2, 6))
    applied = {"applied_accel_rtn_m_s2": np.zeros((1, 3)), "applied_setpoint_theta_rad": np.ones(1)}
    assert node.fits(Truth(1, 355.0, (0, 1), rows, rows, applied_ids=(1,), **applied))
    assert not node.fits(Truth(1, 355.0, (0, 1), rows, rows, applied_ids=(7,), **applied))
    assert not node.fits(Truth(1, 355.0, (0, 9), rows, rows, applied_ids=(1,), **applied))


LINK_FLAGS = ["--sats", "12", "--deorbit-ids", "3", "--steps", "5", "--neighbors", "4",
              "--links", "geometric", "--link-drop", "0.3"]  # fmt: skip


def link_lines(path: Path) -> dict[int, list[tuple[str, np.ndarray]]]:
    """step -> [(label, (2, 3) ends in km)] of the recording's world/links."""
    entity = read_recording(path)["/world/links"]
    strips = next(n for n in entity["columns"] if n.endswith("strips"))
    labels = next(n for n in entity["columns"] if n.endswith("labels"))
    return {
        step: list(zip(names, (np.array(s) for s in lines), strict=True))
        for step, lines, names in zip(entity["steps"], entity["columns"][strips],
                                      entity["columns"][labels], strict=True)
    }  # fmt: skip


def test_a_recording_draws_each_link_by_what_became_of_its_message(tmp_path):
    """12 satellites 30 deg apart, one gap of 60: the first neighbors in sight, the second
    (60 deg) and the pair across the gap out of sight; 30 % of the plans dropped. Each line
    joins its two satellites' recorded positions, and every dropped one is a message the
    link model lost."""
    from ringmpc.messages.links import LinkFaults

    out = tmp_path / "run"
    proc = ringmpc("run", *LINK_FLAGS, "--viewer", "save", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    lines = link_lines(out / "recording.rrd")
    assert sorted(lines) == list(range(5))
    tr = read_traces(out / "traces.csv")
    faults = LinkFaults(drop=0.3)
    kinds: dict[str, int] = {}
    for step, drawn in lines.items():
        rows = tr["step"] == step
        pos = dict(zip(tr["sat"][rows].astype(int),
                       np.column_stack([tr["x_eci_m"], tr["y_eci_m"], tr["z_eci_m"]])[rows] / 1e3,
                       strict=True))  # fmt: skip
        for label, ends in drawn:
            pair, kind = label.split(" ", 1)
            a, b = map(int, pair.split("-"))
            np.testing.assert_allclose(ends, [pos[a], pos[b]], atol=1e-3)  # float32 km
            kinds[kind] = kinds.get(kind, 0) + 1
            lost = faults.dropped(a, b, step) or faults.dropped(b, a, step)
            assert (kind == "dropped") == (lost and kind != "out of sight"), label
            gap = np.degrees(np.arccos(np.dot(pos[a], pos[b]) / np.linalg.norm(pos[a])
                                       / np.linalg.norm(pos[b])))  # fmt: skip
            assert (kind == "out of sight") == (gap > 39.3), label
    assert kinds["out of sight"] == 5 * 12 and kinds["dropped"] > 0 and kinds["direct"] > 0


@pytest.mark.swarm
def test_the_swarm_s_viewer_draws_the_links_the_run_draws(tmp_path):
    proc = ringmpc("swarm", *LINK_FLAGS, "--out", str(tmp_path / "swarm"))
    assert proc.returncode == 0, proc.stderr
    assert (
        ringmpc("run", *LINK_FLAGS, "--viewer", "save", "--out", str(tmp_path / "run")).returncode
        == 0
    )
    swarm, run = (link_lines(tmp_path / d / "recording.rrd") for d in ("swarm", "run"))
    assert {s: [label for label, _ in v] for s, v in swarm.items()} == {
        s: [label for label, _ in v] for s, v in run.items()
    }
