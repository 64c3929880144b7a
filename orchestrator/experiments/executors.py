"""Where a sweep's runs execute: a local process pool (the default) or a dask.distributed
cluster (``ringmpc sweep --executor dask --scheduler tcp://HOST:PORT``, docs/DEPLOY.md).

Either way the orchestrator owns the sweep folder: it decides what is pending (resume), and
every run lands in ``runs/<name>/`` with its ``result.json`` written last. A dask worker runs
the scenario in a scratch folder of its own host and sends the run's files back, so the
workers need ringmpc installed (the same version) but no shared file system.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from tqdm import tqdm

from ringmpc.messages.signals import exit_with
from ringmpc.orchestrator.swarm.launcher import warm_context

# A sweep's server preloads its workers' module too (in-process runs, its results and report:
# 0.06-0.1 s of imports a swarm's server does not spend on the way to its first step).
SWEEP_PRELOAD = ("ringmpc.orchestrator.experiments.sweep",)
EXECUTORS = ("local", "dask")
RUNS_DIR = "runs"
CONNECT_TIMEOUT_S = 10.0
RESULT_FILE = "result.json"  # orchestrator.sim.results.write_run's, the completeness mark


def run_dir(out_dir: Path, spec) -> Path:
    """A run's folder in a sweep's (or a study's) folder: ``runs/<name>/``."""
    return Path(out_dir) / RUNS_DIR / spec.name


class ExecutorError(ValueError):
    """A bad executor option or an unreachable cluster; ``str()``: one line naming the flag."""


def execute_run(spec, out_dir: str) -> str:
    """Run one spec (a RunSpec or any spec with name, scenario_index, scenario()) into its
    folder ``out_dir/runs/<name>``, from scratch (the pool workers' entry point); returns its
    name."""
    from ringmpc.orchestrator.sim.results import write_run
    from ringmpc.orchestrator.sim.runner import run_in_process

    folder = run_dir(Path(out_dir), spec)
    if folder.exists():
        shutil.rmtree(folder)  # half-written: never trust any of it
    write_run(
        folder, run_in_process(spec.scenario()), extra={"sweep_scenario": spec.scenario_index}
    )
    return spec.name


class LocalPool:
    """Runs on a process pool forked from the warm server (its workers import nothing
    themselves), ``jobs`` workers at most (default: every core)."""

    def __init__(self, jobs: int | None = None):
        self.jobs = jobs

    def __enter__(self) -> LocalPool:
        return self

    def __exit__(self, *exc) -> None:
        return None

    def run(self, out_dir: Path, todo: list, bar: tqdm) -> None:
        """Every spec of ``todo`` into ``out_dir``; re-raises the first failure."""
        workers = max(1, min(self.jobs or os.cpu_count() or 1, len(todo)))
        pool = ProcessPoolExecutor(
            max_workers=workers, mp_context=warm_context(also=SWEEP_PRELOAD), initializer=exit_with,
            initargs=(os.getpid(),),
        )  # fmt: skip
        with pool:
            futures = [pool.submit(execute_run, spec, str(out_dir)) for spec in todo]
            try:
                for future in as_completed(futures):
                    bar.set_postfix_str(future.result(), refresh=False)
                    bar.update(1)
            except BaseException:
                pool.shutdown(wait=False, cancel_futures=True)
                raise


def run_remote(spec) -> tuple[str, dict[str, bytes]]:
    """On a dask worker: the run in a scratch folder; its files, by path within the run's
    folder."""
    with tempfile.TemporaryDirectory(prefix="ringmpc-run-") as scratch:
        execute_run(spec, scratch)
        folder = run_dir(Path(scratch), spec)
        files = {
            path.relative_to(folder).as_posix(): path.read_bytes()
            for path in sorted(folder.rglob("*"))
            if path.is_file()
        }
    return spec.name, files


def store_run(folder: Path, files: dict[str, bytes]) -> None:
    """A run's files into ``folder`` (replacing whatever was there), result.json last and
    atomically, as write_run does: a sweep killed mid-way never sees a half-stored run (a run
    is complete iff its result.json is there)."""
    if folder.exists():
        shutil.rmtree(folder)
    for name, data in files.items():
        if name != RESULT_FILE:
            path = folder / name
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / (RESULT_FILE + ".tmp")
    tmp.write_bytes(files[RESULT_FILE])
    os.replace(tmp, folder / RESULT_FILE)


class DaskCluster:
    """Runs on the workers of a running dask.distributed scheduler, as many at once as the
    cluster has threads. Connects on entry: an unreachable scheduler is refused before the
    sweep writes anything."""

    def __init__(self, scheduler: str):
        self.scheduler = scheduler
        self.client = None

    def __enter__(self) -> DaskCluster:
        try:
            from distributed import Client
        except ImportError:
            raise ExecutorError(
                "--executor: dask needs dask.distributed: pip install 'ringmpc[dask]'"
            ) from None
        try:
            self.client = Client(self.scheduler, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise ExecutorError(
                f"--scheduler: no dask scheduler answered at {self.scheduler} within "
                f"{CONNECT_TIMEOUT_S:g} s ({reason})"
            ) from None
        return self

    def __exit__(self, *exc) -> None:
        if self.client is not None:
            self.client.close()
            self.client = None

    def run(self, out_dir: Path, todo: list, bar: tqdm) -> None:
        from distributed import as_completed as completed

        by_name = {spec.name: spec for spec in todo}
        # pure=False: a rerun of the same spec (a resumed sweep) is a new task, not a cache hit
        futures = self.client.map(run_remote, todo, pure=False)
        try:
            for future in completed(futures, loop=self.client.loop):
                name, files = future.result()
                store_run(run_dir(out_dir, by_name[name]), files)
                bar.set_postfix_str(name, refresh=False)
                bar.update(1)
        except BaseException:
            self.client.cancel(futures)
            raise


def executor_for(jobs: int | None, scheduler: str | None):
    """The executor the flags ask for: a dask cluster when a scheduler is given."""
    if scheduler:
        if jobs is not None:
            raise ExecutorError(
                "--jobs: sets the local pool's size; with --executor dask the cluster's "
                "workers decide"
            )
        return DaskCluster(scheduler)
    return LocalPool(jobs)
