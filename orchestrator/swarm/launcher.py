"""Node processes forked from a warm server instead of started cold.

Every node imports numpy, scipy, Clarabel, msgpack and Zenoh: 0.4-1.9 s of CPU per process,
paid 38 times by a swarm on the paper's scenario. multiprocessing's *forkserver* pays it once:
a server process, started by exec (so it inherits no Zenoh session, no thread of ours), imports
``PRELOAD`` and then forks one child per node. Each child runs its node's ``-m`` module as
``python -m`` would, with its own argv, environment, log file and session (process group), and
opens its own Zenoh session after the fork, which is what makes the fork safe.

Nothing that starts threads at import is preloaded: Rerun does (four of them), so the viewer
imports it after its fork; the server runs BLAS on one thread from its start (``SERVER_ENV``),
so there is no OpenBLAS pool to fork either.

The server also builds the QP data of the first swarm that starts it (``warm_context(params)``,
orchestrator/swarm/warm.py): its agents inherit the model instead of each building it.

As with any multiprocessing program, a script that starts nodes must guard its entry with
``if __name__ == "__main__":`` (multiprocessing imports the parent's main module in each child).

A node's parent is then the server, not the orchestrator, so a node watches the orchestrator
itself (by pidfd, messages/signals.py). The server exits once the orchestrator and every node
it forked are gone (each node holds the pipe it watches).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import multiprocessing
import multiprocessing.forkserver
import os
import runpy
import subprocess
import sys
from pathlib import Path

from setproctitle import setproctitle

# The node programs' modules: with them numpy, scipy, Clarabel, msgpack and Zenoh. Nothing here
# starts a thread at import (the viewer's Rerun is imported by the viewer node itself).
PRELOAD = [
    "agents.node",
    "agents.host_node",
    "agents.central_node",
    "plant.node",
    "orchestrator.viewer.observer",
    "orchestrator.experiments.sweep",  # a sweep's workers (in-process runs)
    # multiprocessing re-imports the parent's main script in each child (as __mp_main__); for
    # the `ringmpc` console script that is the CLI: preloaded, it costs nothing
    "orchestrator.cli.main",
    "orchestrator.swarm.warm",  # last: first calls made once, then the heap frozen
]


# One BLAS thread (messages/blas.py), from the server's start: no pool of idle OpenBLAS workers
# that spin after each call (measured in a forked agent: building its controller took 0.20 s of
# CPU with numpy's default pool of two, 0.05 s with one). Read when numpy loads, so it must be
# in the server's environment; each node limits itself again (one_blas_thread) in its main.
SERVER_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
# A folder in a node's environment: the node runs under cProfile and writes its main thread's
# profile there at exit, as <module>-<pid>.prof (benchmarks/bench_swarm.py --profile).
PROFILE_ENV = "RINGMPC_PROFILE_DIR"
# The controller parameters (agents.params.MpcParams as JSON) whose QP data the server builds
# before it forks (orchestrator/swarm/warm.py): set when the server starts, read once.
WARM_PARAMS_ENV = "RINGMPC_WARM_PARAMS"


def warm_context(params=None) -> multiprocessing.context.BaseContext:
    """The multiprocessing context whose processes fork from the warm server (started here,
    with ``SERVER_ENV``, unless it runs). ``params``: the agents.params.MpcParams whose QP
    data a server started now builds for its children (a running server keeps its own)."""
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(PRELOAD)  # only read when the server starts: once per process
    env = dict(SERVER_ENV)
    if params is not None:
        env[WARM_PARAMS_ENV] = json.dumps(dataclasses.asdict(params))
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        multiprocessing.forkserver.ensure_running()  # a no-op once it runs
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return ctx


def _run_module(module: str, argv: list[str], env: dict[str, str], log: str) -> None:
    """In the forked child: become ``python -m module argv...`` with this environment, its own
    session, stdin from /dev/null and stdout and stderr into ``log``."""
    # What `ps` (and /proc/PID/cmdline) shows: the command line it would have had if exec'ed.
    # First: setproctitle finds the memory to write to through the environment, cleared below.
    setproctitle(" ".join([sys.executable, "-m", module, *argv]))
    os.setsid()
    null = os.open(os.devnull, os.O_RDONLY)
    out = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    os.dup2(null, 0)
    os.dup2(out, 1)
    os.dup2(out, 2)
    os.close(null)
    os.close(out)
    os.environ.clear()
    os.environ.update(env)
    sys.argv = [module, *argv]
    run = functools.partial(runpy.run_module, module, run_name="__main__", alter_sys=True)
    profile_dir = env.get(PROFILE_ENV)
    if not profile_dir:
        run()
        return
    import cProfile

    profiler = cProfile.Profile()
    try:
        profiler.runcall(run)
    finally:
        profiler.dump_stats(str(Path(profile_dir) / f"{module}-{os.getpid()}.prof"))


class ForkedProcess:
    """A node forked by the server, with the part of ``subprocess.Popen`` the swarm uses:
    ``pid``, ``poll()``, ``wait(timeout)``, ``send_signal()``, ``kill()``, ``returncode``
    (negative: the signal that ended it, as Popen says)."""

    def __init__(self, args: list[str], env: dict[str, str], log: Path):
        if len(args) < 2 or args[0] != "-m":
            raise ValueError(f"a forked node is started as ['-m', module, ...], not {args}")
        self._process = warm_context().Process(
            target=_run_module,
            args=(args[1], args[2:], env, str(log)),
            name=args[1],
            daemon=True,  # if one is still running when we exit, multiprocessing stops it
        )
        self._process.start()
        self.args = args
        self.pid: int = self._process.pid

    @property
    def returncode(self) -> int | None:
        return self._process.exitcode

    def poll(self) -> int | None:
        return self._process.exitcode

    def wait(self, timeout: float | None = None) -> int:
        self._process.join(timeout)
        if self._process.exitcode is None:
            raise subprocess.TimeoutExpired(self.args, timeout)
        return self._process.exitcode

    def send_signal(self, sig: int) -> None:
        if self._process.exitcode is None:
            os.kill(self.pid, sig)

    def kill(self) -> None:
        self._process.kill()
