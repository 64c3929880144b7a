"""A dask sweep across namespaced hosts (orchestrator/swarm/netns.py): the scheduler on host 0,
a worker on each other host, the orchestrator on the machine's own stack; host 2 cut off in
the middle of the sweep: its runs are redone on host 1, and every run is there once, equal
to the local pool's."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
import threading
import time

import pytest

distributed = pytest.importorskip("distributed")

from ringmpc.orchestrator.experiments.sweep import SweepParams, expand_grid, run_sweep  # noqa: E402
from ringmpc.orchestrator.swarm import netns  # noqa: E402
from tests.test_netns import made_by, needs_netns  # noqa: E402
from tests.test_sweep_dask import results  # noqa: E402

PARAMS = SweepParams(
    scenarios=3, neighbors=(2,), controllers=("fd-mpc", "dmpc-is"), satellites=8, deorbit=2,
    steps=250, seed=5,
)  # fmt: skip
PORT = 8786
# the scheduler forgets a worker it has not heard from for this long, and moves its tasks (a
# worker without a nanny is removed at once; with one, the scheduler first waits 30 s for the
# nanny to restart it)
DASK_ENV = {"DASK_DISTRIBUTED__SCHEDULER__WORKER_TTL": "3s"}


def in_host(host: netns.Host, *args: str, log) -> subprocess.Popen:
    return subprocess.Popen(["ip", "netns", "exec", host.netns, sys.executable, *args],
                            stdout=log, stderr=subprocess.STDOUT, env=os.environ | DASK_ENV,
                            start_new_session=True)  # fmt: skip


@pytest.mark.swarm
@needs_netns
def test_a_sweep_over_namespaced_hosts_redoes_a_cut_off_workers_runs_elsewhere(
    tmp_path, netns_hosts
):
    cluster = netns_hosts(3)
    procs: list[subprocess.Popen] = []
    log = open(tmp_path / "dask.log", "wb")
    try:
        head, one, two = cluster.hosts
        address = f"tcp://{head.address}:{PORT}"
        scheduler = ["-m", "distributed.cli.dask_scheduler", "--host", head.address, "--port",
                     str(PORT), "--no-dashboard"]  # fmt: skip
        procs.append(in_host(head, *scheduler, log=log))
        for host in (one, two):
            procs.append(in_host(host, "-m", "distributed.cli.dask_worker", address,
                                 "--host", host.address, "--nthreads", "1", "--no-nanny",
                                 "--no-dashboard", log=log))  # fmt: skip
        with distributed.Client(address, timeout=30) as client:
            client.wait_for_workers(2, timeout=60)
            on = {w["host"] for w in client.scheduler_info()["workers"].values()}
        assert on == {one.address, two.address}, on

        out = tmp_path / "remote"
        summary = []

        def sweep_there() -> None:
            summary.append(run_sweep(PARAMS, out, scheduler=address))

        sweep = threading.Thread(target=sweep_there, daemon=True)
        sweep.start()
        until = time.monotonic() + 120
        while time.monotonic() < until and len(list(out.glob("runs/*/result.json"))) < 2:
            time.sleep(0.05)
        cut_at = len(list(out.glob("runs/*/result.json")))
        cluster.link_down(2)  # host 2's worker is gone mid-sweep, its run with it
        sweep.join(300)
        assert summary, "the sweep finished without host 2"
        total = len(expand_grid(PARAMS))
        assert 2 <= cut_at < total and summary[0].ran == total, (cut_at, summary)
        with open(out / "runs.csv") as fh:
            folders = [row["run_folder"] for row in csv.DictReader(fh)]
        assert len(folders) == len(set(folders)) == total, "every run there, once"
        assert len(list(out.glob("runs/*"))) == total

        local = tmp_path / "local"
        run_sweep(PARAMS, local, jobs=2)
        assert results(out, PARAMS) == results(local, PARAMS)
    finally:
        for proc in procs:
            if proc.poll() is None:
                os.killpg(proc.pid, 9)
            proc.wait()
        log.close()
        cluster.down()
    assert made_by(cluster.tag) == {"netns": [], "links": []}
