"""`ringmpc sweep`: the pure grid expansion, resuming after a SIGKILL, and one-line errors."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest

from ringmpc.orchestrator.cli.sweep import main as sweep_main
from ringmpc.orchestrator.experiments.sweep import (
    RunSpec,
    SweepError,
    SweepParams,
    expand_grid,
    read_result,
    run_dir,
)
from ringmpc.orchestrator.scenario import Scenario
from ringmpc.orchestrator.sim.result_schema import RESULT_VERSION

SMALL = SweepParams(
    scenarios=3, neighbors=(2, 4), controllers=("fd-mpc", "dmpc-is"), satellites=12,
    deorbit=3, steps=5, seed=7,
)  # fmt: skip


# Grid expansion -------------------------------------------------------------------------


def test_the_grid_has_one_run_per_scenario_p_and_controller():
    specs = expand_grid(SMALL)
    assert len(specs) == 3 * 2 * 2
    assert len({s.name for s in specs}) == len(specs)
    assert {(s.scenario_index, s.neighbors, s.controller) for s in specs} == {
        (j, p, c) for j in range(3) for p in (2, 4) for c in ("fd-mpc", "dmpc-is")
    }


def test_the_paper_grid_has_150_runs():
    specs = expand_grid(SweepParams())
    assert len(specs) == 150
    assert {s.satellites for s in specs} == {40} and {s.steps for s in specs} == {400}
    assert {len(s.deorbited) for s in specs} == {5}


def test_each_scenario_keeps_its_deorbited_set_across_p_and_controller():
    specs = expand_grid(SMALL)
    for j in range(SMALL.scenarios):
        mine = [s for s in specs if s.scenario_index == j]
        drawn = Scenario().replace("ring", satellites=12, deorbit=3, seed=7 + j).deorbited_ids()
        assert {s.deorbited for s in mine} == {tuple(drawn)}
        assert {s.seed for s in mine} == {7 + j}
    assert len({s.deorbited for s in specs}) > 1  # scenarios differ from one another


def test_grid_order_is_deterministic_scenario_then_p_then_controller():
    specs = expand_grid(SMALL)
    assert specs == expand_grid(SMALL)
    keys = [(s.scenario_index, SMALL.neighbors.index(s.neighbors),
             SMALL.controllers.index(s.controller)) for s in specs]  # fmt: skip
    assert keys == sorted(keys)
    assert specs[0].name == "fd-mpc-p2-s0" and specs[-1].name == "dmpc-is-p4-s2"


def test_a_spec_builds_the_scenario_it_names():
    spec = expand_grid(SMALL)[5]
    scenario = spec.scenario()
    assert scenario.controller.kind == spec.controller
    assert scenario.controller.neighbors == spec.neighbors
    assert scenario.ring.seed == spec.seed and scenario.run.steps == 5
    assert tuple(scenario.deorbited_ids()) == spec.deorbited


@pytest.mark.parametrize(
    ("change", "flag"),
    [
        ({"scenarios": 0}, "--scenarios"),
        ({"neighbors": (2, 3)}, "--neighbors"),
        ({"neighbors": (0,)}, "--neighbors"),
        ({"neighbors": (-2,)}, "--neighbors"),
        ({"neighbors": ()}, "--neighbors"),
        ({"neighbors": (2, 2)}, "--neighbors"),
        ({"controllers": ("lqr",)}, "--controllers"),
        ({"controllers": ()}, "--controllers"),
        ({"controllers": ("fd-mpc", "fd-mpc")}, "--controllers"),
        ({"steps": 0}, "--steps"),
        ({"satellites": 1}, "--sats"),
        ({"deorbit": 11}, "--deorbit"),
        ({"deorbit": -1}, "--deorbit"),
    ],
)
def test_bad_sweep_parameters_raise_naming_the_flag(change, flag):
    with pytest.raises(SweepError, match=f"^{flag}:"):
        expand_grid(replace(SMALL, **change))


# Completeness of a run folder ------------------------------------------------------------


def _spec() -> RunSpec:
    return RunSpec(0, 7, "fd-mpc", 2, 12, (1, 2, 3), 5)


def test_a_run_is_complete_only_with_a_matching_result_json(tmp_path):
    spec = _spec()
    folder = tmp_path / "run"
    folder.mkdir()
    (folder / "traces.csv").write_text("step\n0\n")
    assert read_result(folder, spec) is None  # traces but no result.json: half-written
    (folder / "result.json").write_text('{"controller": "fd-mpc", "neigh')
    assert read_result(folder, spec) is None  # truncated JSON
    good = {"result_version": RESULT_VERSION, "controller": "fd-mpc", "neighbors": 2, "seed": 7}
    for key, wrong in (("controller", "dmpc-is"), ("neighbors", 4), ("seed", 8)):
        (folder / "result.json").write_text(json.dumps({**good, key: wrong}))
        assert read_result(folder, spec) is None
    (folder / "result.json").write_text(json.dumps(good))
    assert read_result(folder, spec) is None  # the run's, but none of the tables' fields
    whole = good | {
        "position_error_km": {"mean": 0.4, "max": 0.7}, "deorbited": [1], "total_input": 1.0,
        "delta_v_m_s": 300.0, "optimization_time_s": 2.0, "wall_time_s": 3.0,
        "qp": {"median_ms": 0.2},
    }  # fmt: skip
    (folder / "result.json").write_text(json.dumps(whole))
    assert read_result(folder, spec) == whole
    (folder / "result.json").write_text(json.dumps(whole | {"total_input": "lots"}))
    assert read_result(folder, spec) is None


# Resume after SIGKILL (real processes) ----------------------------------------------------

TINY_FLAGS = [
    "--scenarios", "2", "--neighbors", "2,4", "--controllers", "fd-mpc,centmpc",
    "--sats", "8", "--deorbit", "1", "--steps", "24", "--jobs", "2",
]  # fmt: skip
TINY = SweepParams(2, (2, 4), ("fd-mpc", "centmpc"), 8, 1, 24, 0)


def _start_sweep(out: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "ringmpc.orchestrator.cli.sweep",
            "sweep",
            *TINY_FLAGS,
            "--out",
            str(out),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # its own process group: the pool workers die with it
    )


def _kill_group(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait(timeout=30)


def _wait_for_first_result(out: Path, proc: subprocess.Popen, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not list(out.glob("runs/*/result.json")):
        assert proc.poll() is None, "the sweep ended before any run completed"
        assert time.monotonic() < deadline, "no run completed in time"
        time.sleep(0.02)


def _completed(out: Path) -> dict[str, tuple[int, float]]:
    done = {}
    for spec in expand_grid(TINY):
        result = read_result(run_dir(out, spec), spec)
        if result is not None:
            mtime = (run_dir(out, spec) / "result.json").stat().st_mtime_ns
            done[spec.name] = (mtime, result["wall_time_s"])
    return done


def _kill_after_first_run(out: Path) -> None:
    proc = _start_sweep(out)
    try:
        _wait_for_first_result(out, proc)
    finally:
        _kill_group(proc)


def _fake_half_written_run(out: Path, done: dict) -> Path:
    spec = next(s for s in expand_grid(TINY) if s.name not in done)
    folder = run_dir(out, spec)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "traces.csv").write_text("step,t_s\n0,0.0\n")
    (folder / "left-over").write_text("from the killed attempt\n")
    (folder / "result.json").unlink(missing_ok=True)
    return folder


@pytest.mark.swarm
def test_a_killed_sweep_resumes_without_redoing_completed_runs(tmp_path):
    out = tmp_path / "sweep"
    _kill_after_first_run(out)
    before = _completed(out)
    assert 1 <= len(before) < 8, "the kill should land mid-sweep"
    half = _fake_half_written_run(out, before)
    proc = subprocess.run(
        [sys.executable, "-m", "ringmpc", "sweep", *TINY_FLAGS, "--out", str(out)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert f"{len(before)} already complete, {8 - len(before)} run" in proc.stdout
    after = _completed(out)
    assert len(after) == 8
    assert all(after[name] == stamp for name, stamp in before.items())
    assert not (half / "left-over").exists() and (half / "result.json").exists()
    with open(out / "runs.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["run_folder"] for r in rows] == [f"runs/{s.name}" for s in expand_grid(TINY)]


def test_resuming_with_different_parameters_is_refused_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "sweep"
    out.mkdir()
    (out / "sweep.json").write_text(json.dumps(TINY.to_dict()))
    flags = [f if f != "24" else "30" for f in TINY_FLAGS]  # --steps 30
    assert sweep_main(["sweep", *flags, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--out" in err and "steps" in err
    assert sorted(p.name for p in out.iterdir()) == ["sweep.json"]
    assert json.loads((out / "sweep.json").read_text()) == TINY.to_dict()


@pytest.mark.parametrize("what", ["a file", "a folder of other things"])
def test_a_sweep_refuses_an_out_that_is_not_a_sweep_folder(tmp_path, capsys, what):
    out = tmp_path / "out"
    if what == "a file":
        out.write_text("not a folder\n")
    else:
        out.mkdir()
        (out / "notes.txt").write_text("mine\n")
    assert sweep_main(["sweep", *TINY_FLAGS, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--out" in err
    assert not (out / "sweep.json").exists() and not (out / "runs").exists()


# Command line ----------------------------------------------------------------------------

BAD_FLAGS = [
    (["--controllers", "lqr"], "--controllers"),
    (["--controllers", "centmpc,centmpc"], "--controllers"),
    (["--neighbors", "3"], "--neighbors"),
    (["--neighbors", "2,0"], "--neighbors"),
    (["--neighbors", "-2"], "--neighbors"),
    (["--neighbors", "2,x"], "--neighbors"),
    (["--scenarios", "0"], "--scenarios"),
    (["--scenarios", "many"], "--scenarios"),
    (["--sats", "10", "--deorbit", "9"], "--deorbit"),
    (["--sats", "1"], "--sats"),
    (["--steps", "0"], "--steps"),
    (["--jobs", "0"], "--jobs"),
    (["--seed", "1.5"], "--seed"),
]


def _run_main(argv: list[str]) -> int:
    try:
        return sweep_main(argv)
    except SystemExit as exc:  # argparse's own errors
        return exc.code


@pytest.mark.parametrize(("flags", "named"), BAD_FLAGS)
def test_bad_sweep_flags_exit_2_with_one_line_and_write_nothing(tmp_path, capsys, flags, named):
    out = tmp_path / "never"
    assert _run_main(["sweep", *flags, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and named in err, err
    assert not out.exists()


def test_a_sweep_without_out_is_a_usage_error(capsys):
    assert _run_main(["sweep", "--scenarios", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--out" in err


@pytest.mark.swarm
def test_the_command_line_reports_bad_flags_in_one_line_as_a_real_process(tmp_path):
    out = tmp_path / "never"
    proc = subprocess.run(
        [sys.executable, "-m", "ringmpc.orchestrator.cli.sweep", "sweep", "--neighbors", "5",
         "--out", str(out)],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "--neighbors" in proc.stderr
    assert proc.stdout == "" and not out.exists()


def _children(pid: int) -> list[int]:
    kids = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(stat[1]) == pid:
                kids.append(int(entry))
    return kids


@pytest.mark.swarm
def test_the_pool_dies_with_a_sweep_killed_alone(tmp_path):
    """SIGKILL to the sweep process only (not its group): its fork server and workers leave
    too, instead of idling on as orphans."""
    out = tmp_path / "sweep"
    proc = _start_sweep(out)
    tree: set[int] = set()
    try:
        _wait_for_first_result(out, proc)
        server = _children(proc.pid)
        tree = set(server) | {w for s in server for w in _children(s)}
        assert len(tree) >= 2, "a fork server and its workers"
        proc.kill()
        proc.wait(timeout=30)
        deadline = time.monotonic() + 10.0
        while any(Path(f"/proc/{pid}").exists() for pid in tree):
            assert time.monotonic() < deadline, "pool processes outlived the sweep"
            time.sleep(0.05)
    finally:
        _kill_group(proc)


@pytest.mark.swarm  # the sweep's pool starts worker processes
def test_damaged_run_folders_are_run_again_each_named_once(tmp_path, capsys):
    out = tmp_path / "sweep"
    flags = [*TINY_FLAGS[:-2], "--jobs", "1", "--controllers", "fd-mpc", "--neighbors", "2"]
    assert sweep_main(["sweep", *flags, "--out", str(out)]) == 0
    capsys.readouterr()
    specs = [s for s in expand_grid(replace(TINY, controllers=("fd-mpc",), neighbors=(2,)))]
    assert len(specs) == 2
    first, second = (run_dir(out, s) / "result.json" for s in specs)
    whole = json.loads(first.read_text())
    lacking = {k: v for k, v in whole.items() if k != "position_error_km"}  # parses, no field
    first.write_text(json.dumps(lacking))
    second.write_text(second.read_text()[:200])  # cut off mid-write
    assert (
        read_result(first.parent, specs[0]) is None and read_result(second.parent, specs[1]) is None
    )
    assert sweep_main(["sweep", *flags, "--out", str(out)]) == 0
    captured = capsys.readouterr()
    named = [ln for ln in captured.err.splitlines() if ln.startswith("ringmpc sweep:")]
    assert named == [
        f"ringmpc sweep: runs/{specs[0].name}: result.json has no position_error_km.mean; "
        "run again",
        f"ringmpc sweep: runs/{specs[1].name}: result.json is not JSON (cut off?); run again",
    ], captured.err
    assert "2 runs (0 already complete, 2 run, 2 of them damaged)" in captured.out
    assert json.loads(first.read_text())["position_error_km"] == whole["position_error_km"]
    with open(out / "runs.csv", newline="") as fh:
        assert len(list(csv.DictReader(fh))) == 2  # each once
