"""Node processes forked from a warm server instead of started cold.

Every node imports numpy, scipy, Clarabel, msgpack and Zenoh: 0.4-1.9 s of CPU per process,
paid 38 times by a swarm on the paper's scenario. multiprocessing's *forkserver* pays it once:
a server process, started by exec (so it inherits no Zenoh session, no thread of ours), imports
``PRELOAD`` and then forks one child per node. Each child runs its node's ``-m`` module as
``python -m`` would, with its own argv, environment, log file and session (process group), and
opens its own Zenoh session after the fork, which is what makes the fork safe.

Nothing that starts threads at import is preloaded: Rerun does (four of them), so the viewer
is the one node exec'ed instead (``start_cold``), at the launch, its imports beside the
server's; the server runs BLAS on one thread from its start (``SERVER_ENV``), so there is no
OpenBLAS pool to fork either.

The server also builds the QP data of the first swarm that starts it (``warm_context(params,
controller)``, orchestrator/swarm/warm.py): its agents inherit the model instead of each
building it. `ringmpc swarm` starts the server before its own imports (``start_server_early``,
from orchestrator/cli/entry.py) and hands it the swarm once it knows it, about 0.5 s later:
the command reaches its launch without scipy or Clarabel (docs/PERFORMANCE.md, "Start-up").

As with any multiprocessing program, a script that starts nodes must guard its entry with
``if __name__ == "__main__":`` (multiprocessing imports the parent's main module in each child).

A node's parent is then the server, not the orchestrator, so a node watches the orchestrator
itself (by pidfd, messages/signals.py). The server exits once the orchestrator and every node
it forked are gone (each node holds the pipe it watches).
"""

from __future__ import annotations

import atexit
import dataclasses
import functools
import json
import multiprocessing
import multiprocessing.forkserver
import multiprocessing.util
import os
import runpy
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from setproctitle import setproctitle

from ringmpc.messages.procfs import running
from ringmpc.orchestrator.swarm.netns import ENV_NETNS, enter

# The forked node programs' modules: with them numpy, scipy, Clarabel, msgpack and Zenoh.
# Nothing here starts a thread at import (the viewer, whose Rerun does, is exec'ed instead).
NODE_MODULES = [
    "ringmpc.agents.node",
    "ringmpc.agents.host_node",
    "ringmpc.agents.central_node",
    "ringmpc.plant.node",
]
WARM = (
    "ringmpc.orchestrator.swarm.warm"  # imported last: first calls made once, then the heap frozen
)
PRELOAD = [*NODE_MODULES, WARM]
# A layer above adds its own modules to a server it starts (``also``: the CLI its main, a
# sweep its workers'), between NODE_MODULES and WARM; this layer names none of them.
# Node programs that start threads at import, so that no server can preload them: exec'ed.
COLD_MODULES = {"ringmpc.orchestrator.viewer.node"}  # Rerun starts four


# One BLAS thread (messages/blas.py), from the server's start: no pool of idle OpenBLAS workers
# that spin after each call (measured in a forked agent: building its controller took 0.20 s of
# CPU with numpy's default pool of two, 0.05 s with one). Read when numpy loads, so it must be
# in the server's environment; each node limits itself in its main (keep_one_blas_thread), which
# a forked node finds done already and an exec'ed one (the viewer) does not need.
SERVER_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
# A folder in a node's environment: the node runs under cProfile and writes its main thread's
# profile there at exit, as <module>-<pid>.prof (benchmarks/bench_swarm.py --profile); an
# exec'ed node (start_cold) as <module>-cold.prof, its imports included.
PROFILE_ENV = "RINGMPC_PROFILE_DIR"
# The swarm the server is for, as JSON: its controller (the one kind the server warms up) and
# that controller's parameters (agents.params.MpcParams), whose QP data the server builds
# before it forks (orchestrator/swarm/warm.py): set when the server starts, read once.
WARM_PARAMS_ENV = "RINGMPC_WARM_PARAMS"
# the server's own temporary folder (multiprocessing's socket folder in it, and a handover):
# the server deletes it at its exit (warm.py), which comes after every node's, so nothing is
# left in the temporary folder after any ending, the command's SIGKILL included
SERVER_DIR_ENV = "RINGMPC_SERVER_DIR"
# A server started early (start_server_early, before the command's own imports) is handed the
# swarm in this file instead, which it waits for after its own imports.
WARM_PARAMS_FILE_ENV = "RINGMPC_WARM_PARAMS_FILE"
WARM_COMMAND_ENV = "RINGMPC_WARM_COMMAND_PID"  # the command it waits for, while it lives
_handover: Path | None = None  # the file a server started early waits for, until written


def warm_context(
    params=None, controller: str | None = None, also: tuple[str, ...] = ()
) -> multiprocessing.context.BaseContext:
    """The multiprocessing context whose processes fork from the warm server (started here,
    with ``SERVER_ENV``, unless it runs). ``params``: the agents.params.MpcParams whose QP
    data a server started now, or started early and waiting, builds for its children, and
    ``controller`` the one kind it then warms up (None: every kind); a server that runs and
    waits for nothing keeps its own: a later swarm of another kind in the same process pays
    its first calls in each node (0.15-0.2 s of CPU, warm.py). ``also``: modules a server
    started now preloads too (a sweep's workers', orchestrator/experiments/executors.py)."""
    if params is not None:
        hand_over(params, controller)
    extra = {} if params is None else {WARM_PARAMS_ENV: _as_json(params, controller)}
    return _context(extra, also)


def start_server_early(also: tuple[str, ...] = ()) -> None:
    """Start the warm server now, before this process imports numpy and the rest: the
    server's imports (about 1 s) run beside ours. It then waits for the swarm's parameters
    (:func:`hand_over`; a command that ends first hands over none, at its exit). ``also``:
    modules it preloads too (the command line's, orchestrator/cli/entry.py)."""
    global _handover
    folder = _server_dir()
    _handover = folder / "params.json"
    atexit.register(hand_over, None)  # runs first: the server stops waiting
    _context({WARM_PARAMS_FILE_ENV: str(_handover), WARM_COMMAND_ENV: str(os.getpid())}, also)


def hand_over(params, controller: str | None = None) -> None:
    """Give a server started early, once, the swarm it waits for (params None: none)."""
    global _handover
    if _handover is None:
        return
    path, _handover = _handover, None
    part = path.with_suffix(".part")
    part.write_text("" if params is None else _as_json(params, controller))
    part.replace(path)  # whole or not at all


def _as_json(params, controller: str | None) -> str:
    return json.dumps({"params": dataclasses.asdict(params), "controller": controller})


_server_folder: list[Path] = []  # this process's server folder, once made
SOCKET_PATH_MAX = 104  # bytes of a Unix socket's path (108 on Linux, 104 on some systems)
SOCKET_TAIL = "/ringmpc-server-12345678/pymp-12345678/listener-12345678"  # what is added


def _server_dir() -> Path:
    """The folder the server's temporary files go in (made once; see SERVER_DIR_ENV)."""
    if not _server_folder:
        where = None  # the temporary folder; one too long for the socket's path: /tmp's
        if len(tempfile.gettempdir()) + len(SOCKET_TAIL) >= SOCKET_PATH_MAX and os.path.isdir(
            "/tmp"
        ):
            where = "/tmp"
        folder = Path(tempfile.mkdtemp(prefix="ringmpc-server-", dir=where))
        # a clean ending's: after multiprocessing removes its socket folder inside (at
        # exitpriority -100; a lower one runs later)
        multiprocessing.util.Finalize(
            None, shutil.rmtree, args=(folder,), kwargs={"ignore_errors": True}, exitpriority=-101
        )
        _server_folder.append(folder)
    return _server_folder[0]


def _context(
    extra_env: dict[str, str], also: tuple[str, ...] = ()
) -> multiprocessing.context.BaseContext:
    ctx = multiprocessing.get_context("forkserver")
    # only read when the server starts: once per process
    ctx.set_forkserver_preload([*NODE_MODULES, *also, WARM])
    folder = _server_dir()
    env = SERVER_ENV | extra_env | {SERVER_DIR_ENV: str(folder)}
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    # multiprocessing's socket folder is made on its first use, the server's start: in ours,
    # so the server removes it; unless its socket's path would pass AF_UNIX's 108 bytes
    own_tmp = tempfile.tempdir
    if len(str(folder)) + len(SOCKET_TAIL) < SOCKET_PATH_MAX:
        tempfile.tempdir = str(folder)
    try:
        multiprocessing.forkserver.ensure_running()  # a no-op once it runs
    finally:
        tempfile.tempdir = own_tmp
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
    if env.get(ENV_NETNS):  # a node of a host (--netns-hosts): its network, before any socket
        enter(env[ENV_NETNS])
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


def start_node(args: list[str], env: dict[str, str], log: Path) -> ForkedProcess | subprocess.Popen:
    """A node, ``args`` being ``['-m', module, ...]``: forked from the warm server, or exec'ed
    if its module is one of COLD_MODULES, or once the server is gone (a restarted agent)."""
    cold = _module_of(args) in COLD_MODULES or SERVER_LOST[0]
    return (start_cold if cold else ForkedProcess)(args, env, log)


def _module_of(args: list[str]) -> str:
    """The module a node's ``['-m', module, ...]`` runs; anything else is refused."""
    if len(args) < 2 or args[0] != "-m":
        raise ValueError(f"a node is started as ['-m', module, ...], not {args}")
    return args[1]


def start_cold(args: list[str], env: dict[str, str], log: Path) -> subprocess.Popen:
    """``python args...`` exec'ed, not forked, with what a forked node gets: this environment
    (and ``SERVER_ENV``'s one BLAS thread), its own session, stdin from /dev/null, stdout and
    stderr into ``log``. For the viewer: Rerun starts threads at import, so the server cannot
    preload it, and a viewer forked from the server would start its 0.7 s of imports only once
    the server is up. Exec'ed at the launch, it imports beside the server's own start instead
    (its modules load no solver: tests/test_launcher.py)."""
    profile_dir = env.get(PROFILE_ENV)
    if profile_dir:  # as a forked node's (_run_module), under the profiler's command line
        profile = Path(profile_dir) / f"{_module_of(args)}-cold.prof"
        args = ["-m", "cProfile", "-o", str(profile), *args]
    netns = env.get(ENV_NETNS)
    with open(log, "wb") as out:
        return subprocess.Popen(
            [sys.executable, *args], stdin=subprocess.DEVNULL, stdout=out,
            stderr=subprocess.STDOUT, env=env | SERVER_ENV, start_new_session=True,
            preexec_fn=(lambda: enter(netns)) if netns else None,
        )  # fmt: skip


LOST = 255  # multiprocessing's exit code for a child whose fork server is gone
SERVER_LOST = [False]  # set once a node's server is found gone: later nodes are exec'ed


class ForkedProcess:
    """A node forked by the server, with the part of ``subprocess.Popen`` the swarm uses:
    ``pid``, ``poll()``, ``wait(timeout)``, ``send_signal()``, ``kill()``, ``returncode``
    (negative: the signal that ended it, as Popen says).

    The server reports each node's end. A server that dies (SIGKILLed, say) leaves its
    nodes running, and multiprocessing then says every one of them exited with 255. So a
    255 is checked against /proc: a node still alive is running (``server_lost`` is set),
    and once it has gone its end is 255, its status lost with the server."""

    def __init__(self, args: list[str], env: dict[str, str], log: Path):
        module = _module_of(args)
        self._process = warm_context().Process(
            target=_run_module,
            args=(module, args[2:], env, str(log)),
            name=module,
            daemon=True,  # if one is still running when we exit, multiprocessing stops it
        )
        self._process.start()
        self.args = args
        self.pid: int = self._process.pid
        self.server_lost = False

    @property
    def returncode(self) -> int | None:
        return self.poll()

    def poll(self) -> int | None:
        code = self._process.exitcode
        if code != LOST:
            return code
        if self.server_lost or running(self.pid):  # the server's silence, not the node's end
            self.server_lost = SERVER_LOST[0] = True
            return None if running(self.pid) else LOST
        return code

    def wait(self, timeout: float | None = None) -> int:
        if not self.server_lost:
            self._process.join(timeout)
        until = None if timeout is None else time.monotonic() + timeout
        while (code := self.poll()) is None:
            if until is not None and time.monotonic() >= until:
                raise subprocess.TimeoutExpired(self.args, timeout)
            time.sleep(0.02)
        return code

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            os.kill(self.pid, sig)

    def kill(self) -> None:
        if self.poll() is None:
            os.kill(self.pid, signal.SIGKILL)
