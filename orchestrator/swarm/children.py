"""The swarm's OS processes: started, watched, stopped and reaped, by name.

Children are forked from a warm server that holds no Zenoh session (launcher.py; the viewer,
which cannot be preloaded, is exec'ed), each in its own session and process group, so a
signal reaches them only through the orchestrator, in order; each one watches the
orchestrator and stops by itself when it dies (messages/signals.py).
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from ringmpc.messages.names import Role
from ringmpc.messages.procfs import proc_stat, pss_mb
from ringmpc.messages.signals import child_env
from ringmpc.messages.transport import ENV_PASSWORD, ENV_USER
from ringmpc.orchestrator.swarm.launcher import LOST, ForkedProcess, start_node
from ringmpc.orchestrator.swarm.netns import ENV_NETNS

TERM_GRACE_S = 5.0  # after SIGTERM, before SIGKILL
ROUTER_GRACE_S = 1.0  # a router holds nothing to flush: the nodes' last words are through
RESTARTED = "-restarted"  # the suffix of an agent started again after its crash


def _sats_of(args: list[str]) -> tuple[int, ...]:
    """The satellites a node's command line names (``--sats a,b`` or ``--sat a``)."""
    for flag in ("--sats", "--sat"):
        if flag in args[:-1]:
            return tuple(int(s) for s in args[args.index(flag) + 1].split(","))
    return ()


@dataclass(frozen=True)
class Death:
    """A child that died unplanned: which, what it flew, how."""

    name: str
    sats: tuple[int, ...]
    code: int  # its exit status; -n: killed by signal n
    log: Path
    panic: str | None = None  # a thread of it panicked (its log's words): it was stopped

    @property
    def how(self) -> str:
        if self.panic is not None:
            return f"panicked ({self.panic})"
        if self.code < 0:
            return f"killed by {signal.Signals(-self.code).name}"
        return f"exited with status {self.code}"

    def describe(self) -> str:
        return f"{self.name} {self.how} (see {self.log})"

    def record(self, step: int, host: int = 0) -> dict:
        """result.json's ``deaths`` entry (``host``: the host it ran on, 0 with one)."""
        if self.name.startswith("router"):
            role = "router"
        elif self.name in (Role.CENTRAL, Role.PLANT):
            role = self.name
        else:
            role = Role.AGENT
        return {
            "process": self.name, "role": role, "satellites": list(self.sats), "host": host,
            "exit": self.how, "step": step, "log": str(self.log),
            "said": None if self.panic else last_words(self.log),  # a panic's are in "exit"
        }  # fmt: skip


def last_words(log: Path) -> str | None:
    """A dead node's log's last line (what failed, in its words), or None."""
    try:
        with open(log, "rb") as fh:
            fh.seek(max(fh.seek(0, os.SEEK_END) - 4096, 0))
            lines = [ln.strip() for ln in fh.read().decode(errors="replace").splitlines()]
    except OSError:
        return None
    said = [ln for ln in lines if ln]
    return said[-1][:300] if said else None


@dataclass
class Child:
    name: str  # the role, "agent-<sat>", "router", "router-<i>", "agent-<sat>-restarted"
    proc: ForkedProcess | subprocess.Popen
    log: Path
    killed: bool = False  # by the fault schedule: its death is not a failure
    usage: dict | None = None  # its CPU time and peak memory, read just before it was stopped
    reports: int = 1  # the stats it sends at exit: one per node it runs (an agent host: K)
    sats: tuple[int, ...] = ()  # the satellites it flies (an agent, an agent host)
    log_read: int = 0  # how far its log was looked at for a panic (bytes)

    @property
    def router(self) -> bool:
        return self.name.startswith("router")

    @property
    def running(self) -> bool:
        return self.proc.poll() is None

    def sample_usage(self) -> None:
        """CPU seconds, peak RSS and PSS from /proc while it still runs (a node reports its own
        at exit; this is for the router, which reports nothing). Linux only: else None."""
        stat = proc_stat(self.proc.pid)
        if stat is None:
            return
        try:
            status = Path(f"/proc/{self.proc.pid}/status").read_text()
        except OSError:
            return
        ticks = os.sysconf("SC_CLK_TCK")
        hwm_kb = next((int(line.split()[1]) for line in status.splitlines()
                       if line.startswith("VmHWM:")), 0)  # fmt: skip
        self.usage = {
            "cpu_s": (int(stat[11]) + int(stat[12])) / ticks,  # utime + stime
            "max_rss_mb": hwm_kb / 1024.0,
            "pss_mb": pss_mb(self.proc.pid),
        }

    def panic(self) -> str | None:
        """A panic of one of its threads since the last look, in its log's words, or None.
        A Zenoh thread that panics (its receiving one, say, when Python cannot allocate the
        sample: an address-space limit) ends alone and leaves a process that lives on, deaf;
        only its log says so."""
        try:
            size = self.log.stat().st_size
            if size <= self.log_read:
                return None
            with open(self.log, "rb") as fh:
                start = max(self.log_read, size - PANIC_LOOK_BYTES)  # past it: skipped
                fh.seek(start)
                data = fh.read(size - start)
        except OSError:
            return None
        whole = data.rfind(b"\n") + 1  # a line still being written is read next time whole
        self.log_read = start + whole
        lines = data[:whole].decode(errors="replace").splitlines()
        for k, line in enumerate(lines):
            if PANICKED in line:
                said = lines[k + 1].strip() if k + 1 < len(lines) else ""
                return f"{line.strip()} {said}".strip()[:300]
        return None

    def kill(self) -> None:
        """SIGKILL by the fault schedule, and reap."""
        self.sample_usage()
        self.killed = True
        self.proc.kill()
        self.proc.wait()


PANICKED = "panicked at"  # Rust's words for a thread's panic (Zenoh's threads)
PANIC_LOOK_BYTES = 65536  # of a log's newest bytes


class Children:
    """Every process of one swarm. ``env_for(name)`` adds a child's own credentials (they
    travel by environment: never on a command line, in a log or in a result)."""

    def __init__(
        self, log_dir: Path, env_for: Callable[[str], dict[str, str]],
        place: Callable[[str, tuple[int, ...]], str | None] | None = None,
    ):  # fmt: skip
        """``place(name, sats)``: the network namespace (its path) a child runs in, or None
        (``--netns-hosts``, orchestrator/swarm/netns.py)."""
        self.log_dir, self.env_for, self.place = log_dir, env_for, place
        self.all: list[Child] = []

    def __iter__(self):
        return iter(self.all)

    def __len__(self) -> int:
        return len(self.all)

    def spawn(self, name: str, args: list[str], reports: int = 1) -> Child:
        log = self.log_dir / f"{name}.log"
        env = {k: v for k, v in os.environ.items() if k not in (ENV_USER, ENV_PASSWORD)}
        env |= child_env() | self.env_for(name.removesuffix(RESTARTED))
        sats = _sats_of(args)
        netns = None if self.place is None else self.place(name, sats)
        env |= {ENV_NETNS: netns} if netns else {}
        proc = start_node(args, env, log)
        child = Child(name, proc, log, reports=reports, sats=sats)
        self.all.append(child)
        return child

    def named(self, name: str) -> list[Child]:
        return [c for c in self.all if c.name == name]

    def kill_running(self, name: str) -> None:
        for child in self.named(name):
            if child.running:
                child.kill()

    def kill_routers(self) -> None:
        for child in self.all:
            if child.router and child.running:
                child.kill()

    def server_lost(self) -> bool:
        """Has the fork server died under its nodes (launcher.ForkedProcess)?"""
        return any(getattr(c.proc, "server_lost", False) for c in self.all)

    def nodes_running(self) -> bool:
        return any(c.running for c in self.all if not c.router)

    def failed(self, unknown_ok: bool = False) -> Death | None:
        """A controller (or router) that died with an error while the plant still runs, or
        None. The plant's own end is the run's; a dead viewer is only noted. ``unknown_ok``:
        an end whose status was lost with the fork server is not taken for a failure."""
        for child in self.all:
            code = child.proc.poll()
            if child.name in (Role.PLANT, Role.VIEWER) or child.killed or code in (None, 0):
                continue
            if unknown_ok and code == LOST and getattr(child.proc, "server_lost", False):
                continue
            return Death(child.name, child.sats, code, child.log)
        return None

    def panicked(self) -> Death | None:
        """A running controller or router one of whose threads panicked, stopped now (a deaf
        node would otherwise cost every step its wait until the run's end), or None."""
        for child in self.all:
            if child.name == Role.VIEWER or child.killed or not child.running:
                continue
            panic = child.panic()
            if panic is not None:
                child.proc.kill()
                child.proc.wait()
                return Death(child.name, child.sats, -signal.SIGKILL, child.log, panic)
        return None

    def viewer_failure(self) -> str | None:
        """How the viewer failed (a non-zero status, a signal), or None. It exits 0 by itself
        when told the run is over."""
        for child in self.named(Role.VIEWER):
            code = child.proc.poll()
            if code not in (None, 0):
                how = f"signal {-code}" if code < 0 else f"status {code}"
                return f"exited with {how} (see {child.log})"
        return None

    def expected_reports(self, viewer_gone: bool) -> int:
        """How many nodes should send their stats at exit (not routers, not killed ones)."""
        return sum(
            c.reports
            for c in self.all
            if not c.killed and not c.router and not (c.name == Role.VIEWER and viewer_gone)
        )

    def stop_all(self, grace_s: float = TERM_GRACE_S, sample: bool = True) -> None:
        """SIGTERM every live child (the plant first, so it flushes; the routers last, so the
        others' last words get through), then SIGKILL stragglers; reap all. ``sample``: read
        each router's usage first (a complete run reports it; a stopped start-up does not wait
        for it: on a loaded machine a router's /proc takes up to 0.2 s to read)."""
        routers = [c for c in self.all if c.router]
        nodes = sorted((c for c in self.all if not c.router), key=lambda c: c.name != Role.PLANT)
        for group, grace in ((nodes, grace_s), (routers, min(grace_s, ROUTER_GRACE_S))):
            for child in group:
                if child.running:
                    if child.router and sample:
                        child.sample_usage()
                    child.proc.send_signal(signal.SIGTERM)
            until = time.monotonic() + grace
            for child in group:
                try:
                    child.proc.wait(max(until - time.monotonic(), 0.01))
                except subprocess.TimeoutExpired:
                    child.proc.kill()
                    child.proc.wait()
