"""`ringmpc swarm`: every spacecraft its own OS process, a plant process, a Zenoh router.

The orchestrator runs the router (a Zenoh session in router mode on a free loopback port)
unless ``--connect`` names an external one, spawns the plant and one process per satellite
(or the CentMPC central node), follows progress on the truth key, injects the scheduled
faults, and at the end builds the same ``result.json`` as ``ringmpc run`` from the plant's
traces, plus a ``messaging`` section. Every child is stopped and reaped on completion, Ctrl-C
or SIGTERM. The parts: children (processes), secured (users), follower (the bus), faults,
result; this module only puts them in order.
"""

from __future__ import annotations

import os
import secrets
import signal
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import zenoh

from ringmpc.messages.names import Exit, Role, RunStatus, ViewerMode
from ringmpc.messages.signals import StopFlag
from ringmpc.messages.transport import (
    ENV_LIVENESS_GRACE_S,
    Bus,
    client_config,
    free_loopback_port,
)
from ringmpc.orchestrator.scenario import Built, Scenario, as_built
from ringmpc.orchestrator.sim.results import write_run
from ringmpc.orchestrator.swarm.children import Children, Death
from ringmpc.orchestrator.swarm.faults import FaultInjector, held_steps
from ringmpc.orchestrator.swarm.follower import Follower
from ringmpc.orchestrator.swarm.launcher import LOST, SERVER_LOST, warm_context
from ringmpc.orchestrator.swarm.live import remove_card, replayed, write_card, write_replay
from ringmpc.orchestrator.swarm.netns import Cluster, NetnsError, start_keeper
from ringmpc.orchestrator.swarm.nodes import SwarmNodes, SwarmOptions, swarm_conflict
from ringmpc.orchestrator.swarm.result import (
    hosts_section,
    messaging_section,
    swarm_output,
    traces_from_truths,
    unknown_commands,
    viewer_section,
)
from ringmpc.orchestrator.swarm.secured import SecuredRun
from ringmpc.orchestrator.viewer.observer import keep_serving, prepare, warn
from ringmpc.plant.trace_file import load_traces

# in a mesh, a restarted router must rejoin the others before their tokens reach its clients
# again: with the one router's 0.5 s, a restarted host's agents took the plant for gone in 2
# of 4 runs (12 satellites, 3 hosts); with 2 s in none of 4 (docs/DEPLOY.md)
MESH_GRACE_S = 2.0
STOP_GRACE_S = 10.0  # after the plant is done, how long children get to exit by themselves
LAST_WORDS_S = 0.2  # once they are stopped, how long the stats still missing may take to come


class Swarm:
    def __init__(
        self, scenario: Scenario | Built, out_dir: Path, options: SwarmOptions, run_id=None,
        commanded_s: float | None = None,
    ):  # fmt: skip
        """``scenario``: built here, once, or its bundle; ``commanded_s``: perf_counter at the
        command's start, if known (`ringmpc swarm`)."""
        self.run = as_built(scenario)
        conflict = swarm_conflict(self.run.scenario, options, len(self.run.survivors))
        if conflict:
            raise ValueError(conflict)
        self.scenario, self.out_dir, self.options = self.run.scenario, out_dir, options
        self.run_id = run_id or f"r{os.getpid()}-{secrets.token_hex(4)}"
        self.nodes = SwarmNodes(self.run, out_dir, options, self.run_id)
        self.children = Children(out_dir / "logs", self.env_for, self.place)
        self.cluster: Cluster | None = None  # --netns-hosts: the hosts, once made
        self.keeper = None  # the process that removes them if we die first
        held = options.netns and held_steps(self.scenario.faults)
        self.follower = Follower(
            self.run_id, self.on_step, lambda inj: self.faults.on_injected(inj),
            (lambda k: self.faults.host_faults_at(k)) if held else None,
        )  # fmt: skip
        self.faults = FaultInjector(
            self.run, self.children, self.start_router, self.restarted_agent_args
        )
        self.endpoint = ""
        self.secured: SecuredRun | None = None
        self.commanded_s = commanded_s
        self.launched_s: float | None = None  # perf_counter at the start of execute()
        self.started_s: float | None = None  # perf_counter when the nodes start (router up)
        self.own_counters: dict = {}  # the orchestrator's own bus (rejected truths, stats)
        self.viewer_failure: str | None = None  # the viewer is an observer: noted, not fatal
        self.death: dict | None = None  # a process that died unplanned (result.json "deaths")
        self.server_lost_at: int | None = None  # the step the fork server was found dead at

    # What the parts know, by the names the result and the tests use --------------------
    viewer = property(lambda self: self.nodes.viewer)
    stats = property(lambda self: self.follower.stats)
    last_truth_step = property(lambda self: self.follower.last_truth_step)
    first_truth_s = property(lambda self: self.follower.first_truth_s)
    crashed = property(lambda self: self.faults.crashed)
    router_restarts = property(lambda self: self.faults.router_restarts)

    @property
    def credentials(self):
        return None if self.secured is None else self.secured.credentials

    def env_for(self, user: str) -> dict[str, str]:
        """A child's own environment: its credentials (--secure), and in a mesh of routers
        the longer grace its liveness filter gives a token across a router restart."""
        env = {} if self.secured is None else self.secured.env_for(user)
        if self.options.hosts > 1:
            env[ENV_LIVENESS_GRACE_S] = f"{MESH_GRACE_S:g}"
        return env

    def place(self, name: str, sats: tuple[int, ...]) -> str | None:
        """The namespace a child runs in (--netns-hosts)."""
        return (
            None if self.cluster is None else self.cluster.hosts[self.host_index(name, sats)].path
        )

    def host_index(self, name: str, sats: tuple[int, ...]) -> int:
        """The host of a child, by its name: the routers of the mesh on theirs, the plant, the
        station and the viewer on the first, an agent on its satellite's."""
        if name.startswith("router-host-"):  # router-host-<i>, restarted: router-host-<i>-r<n>
            return int(name.removeprefix("router-host-").split("-")[0])
        if sats:
            return self.nodes.host_of(sats[0])
        if name.startswith("agent-"):  # a restarted agent that claims its satellite
            return self.nodes.host_of(int(name.removeprefix("agent-").split("-")[0]))
        return 0

    def make_hosts(self) -> None:
        """--netns-hosts: the namespaces and their bridge, the keeper that removes them if we
        die before we can, and the first host's router as the run's endpoint."""
        self.cluster = Cluster(secrets.token_hex(3), self.options.hosts)
        try:
            self.cluster.up()
        except NetnsError as exc:
            self.cluster.down()
            raise SwarmError(f"--netns-hosts: {exc}") from None
        self.keeper = start_keeper(self.cluster, self.out_dir / "logs" / "netns-keeper.log")
        self.endpoint = self.cluster.hosts[0].router
        self.faults.cluster = self.cluster  # the network faults between hosts act on it
        self.faults.host_of_child = lambda child: self.host_index(child.name, child.sats)

    def restarted_agent_args(self, sat: int, from_step: int) -> list[str]:
        bound = self.secured is not None
        return self.nodes.restarted_agent_args(self.endpoint, sat, from_step, bound)

    def on_step(self, k: int) -> None:
        self.faults.at_step(k)

    # Start and stop --------------------------------------------------------------------
    def start_router(self) -> None:
        n = self.faults.router_restarts
        secure_dir = None if self.secured is None else self.secured.dir
        router = self.children.spawn(
            "router" if not n else f"router-{n}", self.nodes.router_args(self.endpoint, secure_dir)
        )
        router.sats = self.nodes.carried_by(0)  # whose messages die with it

    def start_mesh(self, stop: StopFlag | None = None) -> None:
        """--hosts H: H - 1 more routers, each joined to the first (the plant's): a star.
        Not a full mesh: there a restarted router missed the first's declarations in 6 of
        20 runs under load (Zenoh 1.10.2), its host's agents cut off for good (docs/DEPLOY.md)."""
        ends = [self.endpoint]
        for i in range(1, self.options.hosts):
            _unless_stopped(stop)
            if self.cluster is not None:  # each host's router on its own address
                ends.append(self.cluster.hosts[i].router)
            else:
                ends.append(f"tcp/127.0.0.1:{free_loopback_port()}")
            router = self.children.spawn(
                f"router-host-{i}", self.nodes.router_args(ends[i], None, ends[:1])
            )
            router.sats = self.nodes.carried_by(i)
        self.nodes.endpoints = ends if len(ends) > 1 else []

    def prepare_nodes(self) -> None:
        """The run's users (when secured) and every node's configuration file."""
        if self.options.secure and self.options.connect is None:
            self.secured = SecuredRun(list(self.run.survivors), self.nodes.roles())
        self.nodes.write_configs()

    def start_viewer(self) -> None:
        """The viewer, first of all: it is the slowest to start (launcher.start_cold)."""
        viewer = self.nodes.viewer_args(self.endpoint)
        if viewer is not None:
            self.children.spawn(Role.VIEWER, viewer)

    def open_session(self, stop: StopFlag | None = None) -> zenoh.Session:
        """The router (unless external; with its users when secured), then our own session."""
        if self.options.connect is None:
            self.start_router()
            self.start_mesh(stop)
            _unless_stopped(stop)
        own = None if self.secured is None else self.secured.own_auth()
        return zenoh.open(client_config(self.endpoint, own))

    def launch(self):
        """The plant, then the controllers (the viewer was started first)."""
        plant = self.children.spawn(Role.PLANT, self.nodes.plant_args(self.endpoint))
        for name, args in self.nodes.controller_args(self.endpoint).items():
            self.children.spawn(name, args, reports=self.nodes.hosted.get(name, 1))
        return plant

    def close(self, sample: bool = True) -> None:
        """Stop and reap every child, and delete the run's secrets (``sample``: read the
        routers' usage first, Children.stop_all)."""
        self.faults.closed = True  # from now on nothing is injected (a truth still queued, say)
        remove_card(self.out_dir)  # `ringmpc inject` finds no run here any more
        self.children.stop_all(sample=sample)
        if self.secured is not None:
            self.secured.forget()

    def remove_hosts(self) -> None:
        """--netns-hosts: the namespaces and the bridge removed, last of all: a session still
        open to a router in a namespace gone would wait out its TCP timeout (10 s) to close."""
        if self.cluster is not None:
            self.cluster.down()
        if self.keeper is not None and self.keeper.poll() is None:
            self.keeper.terminate()  # nothing left for it to remove
            self.keeper.wait()

    # Watching --------------------------------------------------------------------------
    def watch_viewer(self) -> None:
        """Note a viewer that failed while the run goes on: one warning, and result.json says
        so (one that stopped recording early is caught by its step count, see result.py)."""
        if self.viewer_failure is None and not self.faults.closed:
            self.viewer_failure = self.children.viewer_failure()
            if self.viewer_failure is not None:
                warn("ringmpc swarm", self.viewer_failure)

    def follow(self, bus: Bus, plant, stop: StopFlag, progress) -> str:
        """Until the plant ends, a child fails or we are stopped: the run's status."""
        dead = None
        last = self.run.scenario.run.steps
        next_look_s = time.monotonic() + PANIC_LOOK_S
        while plant.running and not stop.stopped and dead is None:
            self.follower.pump(bus, 0.1, progress)
            self.watch_viewer()
            # with the fork server gone an end is seen but not its status: at the run's end
            # (the final truth seen) it is taken as the node's own, not as a failure
            dead = self.children.failed(unknown_ok=self.follower.last_truth_step >= last)
            if dead is None and time.monotonic() >= next_look_s:  # deaf: alive, panicked
                dead, next_look_s = self.children.panicked(), time.monotonic() + PANIC_LOOK_S
            if self.server_lost_at is None and self.children.server_lost():
                self.server_lost_at = max(self.follower.last_truth_step, 0)
                print(f"ringmpc swarm: warning: the fork server died at step "
                      f"{self.server_lost_at}; its nodes run on (their exit statuses are "
                      "lost)", file=sys.stderr)  # fmt: skip
        if stop.stopped:
            return RunStatus.INTERRUPTED
        if dead is not None:
            print(f"ringmpc swarm: {dead.describe()}; stopping the run", file=sys.stderr)
            step = max(self.follower.last_truth_step, 0)
            self.death = dead.record(step, self.host_index(dead.name, dead.sats))
            return f"failed: {dead.name} {dead.how} at step {step}"
        code = plant.proc.returncode
        lost = getattr(plant.proc, "server_lost", False) and code == LOST
        if code == 0 or (lost and self.follower.last_truth_step >= last):
            return RunStatus.COMPLETE
        gone = Death(plant.name, (), code, plant.log)
        if code < 0 or code == Exit.FAILED:  # died, not ended by its own verdict (not ready)
            self.death = gone.record(max(self.follower.last_truth_step, 0))
        print(f"ringmpc swarm: the plant {gone.how}; stopping the run", file=sys.stderr)
        return f"plant {gone.how}"

    def collect_reports(self, bus: Bus) -> None:
        """After the plant: every node's stats, and the nodes' own exits, within the grace."""
        until = time.monotonic() + STOP_GRACE_S
        while self.reports_missing() and time.monotonic() < until:
            self.follower.pump(bus, 0.05)
            self.watch_viewer()
        while time.monotonic() < until and self.children.nodes_running():
            self.follower.pump(bus, 0.05)

    def last_words(self, bus: Bus) -> None:
        """Once every child is stopped: the stats queued, and those stopped nodes sent on their
        way out while any are missing, for at most LAST_WORDS_S (a complete run has them all:
        no wait)."""
        until = time.monotonic() + LAST_WORDS_S
        self.follower.pump(bus, 0.0)
        while self.reports_missing() and time.monotonic() < until:
            self.follower.pump(bus, min(0.02, max(until - time.monotonic(), 0.0)))

    def reports_missing(self) -> bool:
        return len(self.stats) < self.children.expected_reports(self.viewer_failure is not None)

    # The run ---------------------------------------------------------------------------
    def execute(self, stop: StopFlag, progress=None) -> tuple[str, float]:
        (self.out_dir / "logs").mkdir(parents=True, exist_ok=True)
        self.nodes.viewer = prepare(self.options.viewer, self.out_dir)
        if self.viewer.note:
            print(f"ringmpc swarm: {self.viewer.note}", file=sys.stderr)
        t_start = self.launched_s = time.perf_counter()
        self.endpoint = self.options.connect or f"tcp/127.0.0.1:{free_loopback_port()}"
        # a server started now (or waiting since the command's start) builds our QP data;
        # one that died under an earlier run is started again, and this run forks from it
        SERVER_LOST[0] = False
        warm_context(self.run.params, self.run.controller)
        try:
            if self.options.netns:
                self.make_hosts()
            self.prepare_nodes()
            _unless_stopped(stop)
            self.start_viewer()
            session = self.open_session(stop)
            _unless_stopped(stop, session)
            operator = None if self.secured is None else self.secured.operator_env
            hosts = () if self.cluster is None else self.cluster.hosts
            write_card(self.out_dir, self.run_id, self.endpoint, operator, hosts)
        except BaseException:  # nothing is left running, and the run's secrets are deleted
            self.close(sample=False)
            self.viewer.stop()
            self.remove_hosts()
            raise
        bus = Bus(session, publishers=False)  # it puts little, and may authenticate itself
        status = RunStatus.FAILED
        try:
            self.follower.subscribe(bus)
            self.started_s = time.perf_counter()
            _unless_stopped(stop)
            plant = self.launch()
            status = self.follow(bus, plant, stop, progress)
            if status == RunStatus.COMPLETE:  # a failed run is stopped at once: no grace
                self.collect_reports(bus)
        finally:
            self.close(sample=not stop.stopped)
            self.last_words(bus)
            self.own_counters = bus.counters()
            bus.close()
            if self.options.viewer == ViewerMode.SERVE and not stop.stopped:
                keep_serving(self.viewer)
            self.viewer.stop()
            session.close()
            self.remove_hosts()
        return status, time.perf_counter() - t_start


def run_swarm(
    scenario: Scenario | Built, out_dir: Path, options: SwarmOptions, progress=None, swarm=None
) -> dict:
    """Run the swarm (``swarm``: a Swarm built by the caller, to watch it) and write the run
    folder; returns result.json's content."""
    out_dir.mkdir(parents=True, exist_ok=True)
    swarm = swarm or Swarm(scenario, out_dir, options)
    with StopFlag() as stop:
        status, wall_s = swarm.execute(stop, progress)
    traces_path = out_dir / "swarm_traces.npz"
    written = _plant_traces(traces_path)  # None: none, or none readable (a full disk's)
    from_truths = None if written is not None else traces_from_truths(swarm, status)
    if written is None and from_truths is None:
        if stop.stopped:  # before the plant had anything to write
            raise SwarmInterrupted(signal.Signals(stop.signal).name)
        raise SwarmError(f"swarm {status}: the plant wrote no traces (see {out_dir / 'logs'})")
    traces, meta = from_truths or written
    injections = meta.get("injections") or {}
    flown = swarm.run  # the scenario as flown: with the faults injected live written in
    if injections.get("accepted"):
        flown = as_built(replayed(swarm.scenario, injections["faults"]))
        injections = injections | {"replay": str(write_replay(out_dir, flown.scenario))}
    output = swarm_output(swarm, traces, meta, wall_s, flown)
    extra = {
        "messaging": messaging_section(swarm, meta, wall_s, traces),
        "complete": status == RunStatus.COMPLETE,
        "viewer": viewer_section(swarm, meta, status),
    }
    hosts = hosts_section(swarm, meta, traces)
    if hosts is not None:
        extra["hosts"] = hosts
    if injections:
        extra["injections"] = injections
    if stop.stopped:
        extra["interrupted_by"] = signal.Signals(stop.signal).name
    degraded = _degraded(extra["messaging"], traces) if status == RunStatus.COMPLETE else None
    if degraded is not None:  # every step ran, but too many commands came late
        extra |= {"status": DEGRADED, "degraded": degraded}
    if swarm.server_lost_at is not None:
        extra["fork_server_lost_at_step"] = swarm.server_lost_at
    adjust = None
    if swarm.death is not None:  # named in result.json, not on stderr alone
        extra |= {"status": status, "deaths": [swarm.death]}
        adjust = _crashed(swarm.death)
    if from_truths is not None:  # the plant died: what the orchestrator saw
        extra |= {"status": status, "traces_from": "orchestrator truths"}
        return write_run(out_dir, output, extra, adjust=_both(unknown_commands, adjust))
    return write_run(out_dir, output, extra, adjust=adjust)


PANIC_LOOK_S = 1.0  # how often the nodes' logs are looked at for a panicked thread
DEGRADED = "complete-degraded"
DEGRADED_MISS_SHARE = 0.01  # of the commands due: above it a complete run is degraded


def _degraded(messaging: dict, traces) -> dict | None:
    """Why a complete run is degraded (its deadline misses above DEGRADED_MISS_SHARE of the
    commands due), or None."""
    due = int(np.sum(traces.active[:-1]))
    misses = int(messaging.get("deadline_misses", 0))
    if not due or misses <= DEGRADED_MISS_SHARE * due:
        return None
    return {"deadline_misses": misses, "commands_due": due, "share": misses / due,
            "threshold": DEGRADED_MISS_SHARE}  # fmt: skip


def _crashed(death: dict):
    """result.json's crash counters with the satellites of a process that died unplanned."""

    def adjust(result: dict) -> dict:
        faults = result["faults"]
        for sat in death["satellites"]:
            row = faults["per_sat"].setdefault(str(sat), {})
            row["crashes"] = row.get("crashes", 0) + 1
            faults["total"]["crashes"] = faults["total"].get("crashes", 0) + 1
        return result

    return adjust


def _both(first, second):
    return first if second is None else (lambda result: second(first(result)))


def _plant_traces(path: Path):
    """The plant's traces file, loaded, or None when there is none or it cannot be read (the
    plant writes it atomically; a file cut off by a full disk is not taken)."""
    if not path.exists():
        return None
    try:
        return load_traces(path)
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        return None


class SwarmError(RuntimeError):
    pass


class SwarmInterrupted(SwarmError):
    """Stopped by a signal (its name) before the first step: there is nothing to write."""


def _unless_stopped(stop: StopFlag | None, session=None) -> None:
    """Between the start-up's phases: a signal taken stops the start-up here (SIGTERM is
    honoured within a phase, not after the whole start-up)."""
    if stop is not None and stop.stopped:
        if session is not None:
            session.close()
        raise SwarmInterrupted(signal.Signals(stop.signal).name)


__all__ = ["Swarm", "SwarmError", "SwarmInterrupted", "SwarmOptions", "run_swarm"]
