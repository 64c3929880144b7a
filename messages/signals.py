"""SIGTERM / SIGINT, and the death of the process that started us, as a flag the main loop
polls (never block or lock in a handler).

A child of ``ringmpc swarm`` is given the orchestrator's PID in ``RINGMPC_PARENT_PID`` (the
process that started the swarm; a node's parent is the fork server in between, see
orchestrator/swarm/launcher.py). A watcher thread holds a pidfd of that process, which becomes
readable when it dies, killed or not (and names that process only, whatever PID is reused
after it): within ``PARENT_POLL_S`` the node stops as SIGTERM would. No node outlives the
orchestrator that started it (a node started by hand has no such variable: no watch).
"""

from __future__ import annotations

import os
import select
import signal
import threading

STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT)
ENV_PARENT_PID = "RINGMPC_PARENT_PID"
PARENT_POLL_S = 0.25


class StopFlag:
    """Set by SIGTERM or SIGINT (``signal``) or by the parent's death (``parent_gone``); as a
    context manager it restores the previous handlers."""

    def __init__(self) -> None:
        self.stopped = False
        self.signal: int | None = None
        self.parent_gone = False
        self._previous: dict = {}
        self._done = threading.Event()

    def install(self) -> StopFlag:
        for sig in STOP_SIGNALS:
            self._previous[sig] = signal.signal(sig, self._handler)
        parent = os.environ.get(ENV_PARENT_PID, "")
        if parent.isdigit():
            threading.Thread(
                target=self._watch_parent, args=(int(parent),), name="parent-watch", daemon=True
            ).start()
        return self

    def restore(self) -> None:
        self._done.set()
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()

    def __enter__(self) -> StopFlag:
        return self.install()

    def __exit__(self, *_exc) -> None:
        self.restore()

    def _handler(self, signum, _frame) -> None:
        self.stopped = True
        self.signal = signum

    def _watch_parent(self, parent_pid: int) -> None:
        try:
            pidfd = os.pidfd_open(parent_pid)
        except ProcessLookupError:  # gone before we looked
            self._parent_died()
            return
        try:
            while not self._done.is_set():
                if select.select([pidfd], [], [], PARENT_POLL_S)[0]:
                    self._parent_died()
                    return
        finally:
            os.close(pidfd)

    def _parent_died(self) -> None:
        self.parent_gone = True
        self.stopped = True


def child_env() -> dict[str, str]:
    """The variable that makes a child watch us."""
    return {ENV_PARENT_PID: str(os.getpid())}


def exit_with(pid: int, status: int = 1) -> None:
    """Leave (``os._exit(status)``) as soon as process ``pid`` dies: a pool worker of a sweep
    whose orchestrator was killed must not live on. Starts a daemon thread; never blocks."""

    def watch() -> None:
        try:
            pidfd = os.pidfd_open(pid)
        except ProcessLookupError:
            os._exit(status)
        select.select([pidfd], [], [])
        os._exit(status)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()
