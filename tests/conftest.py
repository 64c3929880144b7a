"""Shared fixtures: the paper's reference orbit and controller parameters; the fast lane's guard
(a test not marked `swarm` starts no process)."""

from __future__ import annotations

import _posixsubprocess
import contextlib
import multiprocessing.process
import os
import subprocess

import numpy as np
import pytest

from ringmpc.agents.params import MpcParams
from ringmpc.messages.blas import one_blas_thread
from ringmpc.plant.orbit import ReferenceOrbit

# The tests' own simulations (tests/sim_network.py) run BLAS as every ringmpc process does
one_blas_thread()


@pytest.fixture(scope="session")
def ref() -> ReferenceOrbit:
    return ReferenceOrbit()


@pytest.fixture(scope="session")
def params(ref) -> MpcParams:
    return MpcParams(radius_m=ref.radius_m, mean_motion_rad_s=ref.mean_motion_rad_s)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)


# --- The fast lane (`pytest -m "not swarm"`) starts no process ---------------------------------
# A test that starts an OS process (a node, a router, the swarm, the CLI as a subprocess, a
# process pool or cluster) is marked `swarm`. For every other test the hooks below make each way
# of starting one raise ProcessStarted, naming the test and the call, from its fixtures' setup
# to its teardown: what the fast lane promises is checked, not hoped. Only the test's own phases
# are guarded: pytest and the libraries may start processes at import or collection as they like.

SWARM_MARKER = (
    "swarm: starts OS processes (nodes, routers, the CLI as a subprocess); "
    "the fast lane is -m 'not swarm'"
)


def pytest_configure(config) -> None:
    # registered in pyproject.toml's [tool.pytest.ini_options]; here too if that line is missing,
    # so that --strict-markers accepts the marker either way
    if not any(line.split(":")[0].strip() == "swarm" for line in config.getini("markers")):
        config.addinivalue_line("markers", SWARM_MARKER)


class ProcessStarted(pytest.fail.Exception):
    """A test not marked `swarm` tried to start a process (a BaseException, as pytest.fail's is:
    no ``except Exception`` of the code under test swallows it)."""


def _shown(value) -> str:
    if isinstance(value, multiprocessing.process.BaseProcess):
        target = getattr(value, "_target", None)
        return f"{value.name}, target {getattr(target, '__qualname__', target)}"
    text = " ".join(map(str, value)) if isinstance(value, list | tuple) else repr(value)
    return text if len(text) <= 200 else text[:200] + " ..."


# (owner, attribute, the call's name, which of its arguments the message shows): every way this
# process can start another. subprocess.run / call / check_output / Popen and os.popen reach
# Popen._execute_child (by fork_exec or posix_spawn); multiprocessing's Process.start then
# os.fork (fork) or fork_exec (spawn, forkserver: multiprocessing.util.spawnv_passfds), as does
# concurrent.futures' process pool; os.spawn* and pty.fork go through os.fork.
_STARTERS = [
    (subprocess.Popen, "_execute_child", "subprocess.Popen", 1),  # (self, args, ...)
    (multiprocessing.process.BaseProcess, "start", "multiprocessing Process.start", 0),
    (_posixsubprocess, "fork_exec", "_posixsubprocess.fork_exec", 0),  # (args, ...)
    (os, "fork", "os.fork", None),
    (os, "forkpty", "os.forkpty", None),
    (os, "posix_spawn", "os.posix_spawn", 1),  # (path, argv, env, ...)
    (os, "posix_spawnp", "os.posix_spawnp", 1),
    (os, "system", "os.system", 0),  # (command)
]


def _refusal(who: str, caught: list[str], name: str, shown: int | None):
    def refuse(*args, **kwargs):
        call = f"{name}({_shown(args[shown]) if shown is not None and len(args) > shown else ''})"
        message = (
            f"{who} is not marked swarm but started a process: {call}. Mark it "
            f"@pytest.mark.swarm (the fast lane, -m 'not swarm', starts no process)"
        )
        caught.append(message)
        raise ProcessStarted(message)

    return refuse


_GUARDS: list[tuple[str, list[str]]] = []  # the active guards' (who, caught), innermost last
FORK_CHILD_EXIT = 70  # the status of the child of a fork no patch could refuse


def _fork_not_refused() -> None:
    """A fork the patches did not see (``os.fork`` looked up before them, or a fork from C)
    cannot be refused once under way: it is recorded, and its child ends at once (below)."""
    if _GUARDS:
        who, caught = _GUARDS[-1]
        caught.append(
            f"{who} is not marked swarm but forked, past the guard's patches (a reference to "
            f"os.fork taken before them, or a fork from C); its child was ended at once. Mark "
            f"it @pytest.mark.swarm (the fast lane, -m 'not swarm', starts no process)"
        )


def _end_the_child() -> None:
    if _GUARDS:  # a copy of this test session must not go on in the child
        os._exit(FORK_CHILD_EXIT)


os.register_at_fork(before=_fork_not_refused, after_in_child=_end_the_child)


@contextlib.contextmanager
def processes_forbidden(who: str, caught: list[str] | None = None):
    """While inside, every process start raises ProcessStarted naming ``who`` and the call (its
    message also appended to ``caught``, for a test that catches the error and goes on)."""
    caught = [] if caught is None else caught
    with pytest.MonkeyPatch.context() as mp:
        for owner, attribute, name, shown in _STARTERS:
            if hasattr(owner, attribute):
                mp.setattr(owner, attribute, _refusal(who, caught, name, shown))
        _GUARDS.append((who, caught))
        try:
            yield caught
        finally:
            _GUARDS.pop()


def _fast_lane(item, phase: str):
    if item.get_closest_marker("swarm") is not None:
        return (yield)
    with processes_forbidden(f"{item.nodeid} ({phase})") as caught:
        try:
            result = yield
        except ProcessStarted:
            raise
        except BaseException as exc:
            if caught:  # the refusal was swallowed and the test failed otherwise: say why
                raise ProcessStarted(caught[0]) from exc
            raise
    if caught:  # the refusal was swallowed and the test went on
        raise ProcessStarted(caught[0] + " (the error was caught, and the test went on)")
    return result


@pytest.fixture
def netns_hosts():
    """``make(count)``: a cluster of that many namespaced hosts (orchestrator/swarm/netns.py),
    each removed by the test, whatever happens (skipped where namespaces cannot be made)."""
    from ringmpc.orchestrator.swarm import netns

    why = netns.available()
    if why is not None:
        pytest.skip(why)
    made = []

    def make(count: int):
        made.append(netns.Cluster("tst" + os.urandom(2).hex()[:3], count).up())
        return made[-1]

    yield make
    for cluster in made:
        cluster.down()


_NETWORK_BEFORE: dict[str, dict] = {}  # a swarm test's namespaces and links at its setup


def _network_now() -> dict | None:
    """The namespaces and interfaces orchestrator/swarm/netns.py could have made, or None
    where there are none to look at (not root, no iproute2)."""
    from ringmpc.orchestrator.swarm import netns

    if netns.available() is not None:
        return None
    return {kind: set(names) for kind, names in netns.leftovers().items()}


@pytest.hookimpl(wrapper=True)
def pytest_runtest_setup(item):
    if item.get_closest_marker("swarm") is not None:
        _NETWORK_BEFORE[item.nodeid] = _network_now()
    return (yield from _fast_lane(item, "setup"))


@pytest.hookimpl(wrapper=True)
def pytest_runtest_call(item):
    return (yield from _fast_lane(item, "call"))


@pytest.hookimpl(wrapper=True)
def pytest_runtest_teardown(item):
    result = yield from _fast_lane(item, "teardown")
    before = _NETWORK_BEFORE.pop(item.nodeid, None)
    if before is not None:  # a swarm test leaves no namespace, veth or bridge of its own
        after = _network_now() or {}
        left = {kind: sorted(after[kind] - before[kind]) for kind in after}
        assert not any(left.values()), f"{item.nodeid} left network namespaces or links: {left}"
    return result
