"""`ringmpc sweep --executor dask`: a real dask.distributed cluster on loopback (a
LocalCluster of worker processes) runs the same sweep as the local pool, result for result;
it resumes; every worker process is gone afterwards; bad executor flags are one-line errors
that write nothing."""

from __future__ import annotations

import json
import os
import time

import pytest

distributed = pytest.importorskip("distributed")

from ringmpc.messages.transport import free_loopback_port  # noqa: E402
from ringmpc.orchestrator.experiments.executors import store_run  # noqa: E402
from ringmpc.orchestrator.experiments.sweep import (  # noqa: E402
    SweepParams,
    expand_grid,
    run_dir,
    run_sweep,
)
from tests.cli_main import ringmpc_in_process as ringmpc  # noqa: E402
from tests.test_bad_input import assert_refused  # noqa: E402

PARAMS = SweepParams(
    scenarios=2, neighbors=(2,), controllers=("fd-mpc", "dmpc-is"), satellites=8, deorbit=2,
    steps=12, seed=3,
)  # fmt: skip
# what two runs of the same spec must share (the rest are wall and solve times)
SAME = (
    "position_error_km", "position_error_history_km", "total_input", "delta_v_m_s",
    "deorbited", "survivors", "plant_rhs_evaluations", "scenario",
)  # fmt: skip


@pytest.fixture
def cluster():
    """Two single-threaded worker processes and a scheduler, all on 127.0.0.1; closed by the
    test, which also checks that the workers' PIDs are gone."""
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
        dashboard_address="127.0.0.1:0", silence_logs=40,  # a free port, never a fixed one
    ) as lc:  # fmt: skip
        with distributed.Client(lc) as client:
            pids = list(client.run(os.getpid).values())
        yield lc
    for pid in pids:
        assert not _alive(pid), f"dask worker {pid} outlived its cluster"


def _alive(pid: int, wait_s: float = 10.0) -> bool:
    deadline = time.monotonic() + wait_s
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        time.sleep(0.05)
    return True


def results(out, params: SweepParams = PARAMS) -> dict[str, dict]:
    """Each run's result fields that two runs of its spec must share, by run name."""
    found = {}
    for spec in expand_grid(params):
        result = json.loads((run_dir(out, spec) / "result.json").read_text())
        found[spec.name] = {k: result.get(k) for k in SAME}
    return found


@pytest.mark.swarm
def test_a_dask_cluster_runs_the_same_sweep_as_the_local_pool_and_resumes(cluster, tmp_path):
    local, remote = tmp_path / "local", tmp_path / "dask"
    run_sweep(PARAMS, local, jobs=2)
    summary = run_sweep(PARAMS, remote, scheduler=cluster.scheduler_address)
    assert (summary.total, summary.ran) == (4, 4)
    assert results(remote) == results(local)
    # the files a run writes all came back, not only result.json
    for spec in expand_grid(PARAMS):
        assert sorted(p.name for p in run_dir(remote, spec).iterdir()) == sorted(
            p.name for p in run_dir(local, spec).iterdir()
        )
    assert (remote / "runs.csv").read_text().count("\n") == 5  # header + 4 runs
    # resumed: nothing left to do; with one run's result gone, that run alone again
    assert run_sweep(PARAMS, remote, scheduler=cluster.scheduler_address).ran == 0
    gone = expand_grid(PARAMS)[1]
    (run_dir(remote, gone) / "result.json").unlink()
    again = run_sweep(PARAMS, remote, scheduler=cluster.scheduler_address)
    assert (again.skipped, again.ran) == (3, 1)
    assert results(remote) == results(local)


def test_a_stored_run_writes_its_result_last(tmp_path):
    folder = tmp_path / "runs" / "x"
    (folder).mkdir(parents=True)
    (folder / "stale").write_text("from an earlier attempt")
    store_run(folder, {"result.json": b"{}", "traces.csv": b"step\n", "logs/a.log": b"a"})
    assert sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file()) == [
        "logs/a.log", "result.json", "traces.csv",
    ]  # fmt: skip
    mtimes = {p.name: p.stat().st_mtime_ns for p in folder.rglob("*") if p.is_file()}
    assert mtimes["result.json"] >= max(mtimes.values())


FLAGS = ["--scenarios", "1", "--neighbors", "2", "--sats", "8", "--deorbit", "1", "--steps", "4"]


@pytest.mark.parametrize(
    ("extra", "named"),
    [
        (["--executor", "dask"], "--scheduler"),
        (["--scheduler", "tcp://127.0.0.1:1"], "--scheduler"),
        (["--executor", "dask", "--scheduler", "tcp://127.0.0.1:1", "--jobs", "2"], "--jobs"),
        (["--executor", "spark"], "--executor"),
    ],
)
def test_bad_executor_flags_are_one_line_errors_that_write_nothing(tmp_path, extra, named):
    out = tmp_path / "never"
    assert_refused(ringmpc("sweep", *FLAGS, *extra, "--out", str(out)), named, out)


def test_an_unreachable_scheduler_is_refused_before_anything_is_written(tmp_path):
    out = tmp_path / "never"
    address = f"tcp://127.0.0.1:{free_loopback_port()}"  # nothing listens there
    proc = ringmpc("sweep", *FLAGS, "--executor", "dask", "--scheduler", address, "--out", str(out))
    assert_refused(proc, "--scheduler", out)
    assert address in proc.stderr
