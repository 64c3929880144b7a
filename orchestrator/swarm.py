"""`ringmpc swarm`: every spacecraft its own OS process, a plant process, a Zenoh router.

The orchestrator runs the router (a Zenoh session in router mode on a free loopback port)
unless ``--connect`` names an external one, spawns the plant and one process per satellite
(or the CentMPC central node), follows progress on the truth key, and at the end builds the
same ``result.json`` as ``ringmpc run`` from the plant's traces, plus a ``messaging`` section.
Children are spawned (never forked from a process with a session), each in its own process
group; every one is stopped and reaped on completion, Ctrl-C or SIGTERM.
"""

from __future__ import annotations

import os
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import zenoh

from messages import keys
from messages.schemas import NodeStats, Truth
from messages.security import RunCredentials, client_auth
from messages.signals import StopFlag
from messages.transport import (
    ENV_PASSWORD,
    ENV_USER,
    MAX_AHEAD,
    Bus,
    client_config,
    free_loopback_port,
    next_event,
)
from orchestrator.results import write_run
from orchestrator.runner import RunOutput
from orchestrator.scenario import Scenario
from orchestrator.swarm_nodes import SwarmNodes, SwarmOptions
from orchestrator.viewing import (
    ViewerTarget,
    keep_serving,
    prepare,
    viewer_report,
    warn,
)
from plant.trace_file import load_traces

STOP_GRACE_S = 10.0  # after the plant is done, how long children get to exit by themselves
TERM_GRACE_S = 5.0  # after SIGTERM, before SIGKILL


@dataclass
class Child:
    name: str
    proc: subprocess.Popen
    log: Path
    killed: bool = False  # by the fault schedule: its death is not a failure

    @property
    def router(self) -> bool:
        return self.name.startswith("router")

    def kill(self) -> None:
        """SIGKILL by the fault schedule, and reap."""
        self.killed = True
        self.proc.kill()
        self.proc.wait()


class Swarm:
    def __init__(self, scenario: Scenario, out_dir: Path, options: SwarmOptions, run_id=None):
        self.scenario, self.out_dir, self.options = scenario, out_dir, options
        self.run_id = run_id or f"r{os.getpid()}-{secrets.token_hex(4)}"
        self.children: list[Child] = []
        self.nodes = SwarmNodes(scenario, out_dir, options, self.run_id)
        self.stats: dict[str, NodeStats] = {}
        self.last_truth_step = -1
        self.started_s: float | None = None  # perf_counter at launch
        self.first_truth_s: float | None = None  # perf_counter when step 0 was seen
        self.events = scenario.events()
        self.crashed: dict[int, int] = {}  # sat -> the step its agent was SIGKILLed
        self.endpoint = ""
        self.router_restarts = 0
        self.closing = False
        self.own_counters: dict = {}  # the orchestrator's own bus (rejected truths, stats)
        self.credentials: RunCredentials | None = None
        self.secret_dir: str | None = None  # the router's user dictionary (secure), deleted
        self.viewer_failure: str | None = None  # the viewer is an observer: noted, not fatal

    @property
    def viewer(self) -> ViewerTarget:
        return self.nodes.viewer

    # Processes -------------------------------------------------------------------------
    def child_env(self, name: str) -> dict[str, str]:
        """Our environment without credentials, plus the child's own when secured (they
        travel by environment: never on a command line, in a log or in a result)."""
        env = {k: v for k, v in os.environ.items() if k not in (ENV_USER, ENV_PASSWORD)}
        user = name.removesuffix("-restarted")
        if self.credentials is not None and user in self.credentials.users:
            env |= self.credentials.env_for(user)
        return env

    def spawn(self, name: str, args: list[str]) -> Child:
        log = self.out_dir / "logs" / f"{name}.log"
        with open(log, "wb") as fh:
            proc = subprocess.Popen(
                [sys.executable, *args],
                stdin=subprocess.DEVNULL,
                stdout=fh,
                stderr=subprocess.STDOUT,
                env=self.child_env(name),
                start_new_session=True,  # our signals reach them only through us, in order
            )
        child = Child(name, proc, log)
        self.children.append(child)
        return child

    def router_args(self, endpoint: str) -> list[str]:
        args = ["-m", "orchestrator.router_node", "--listen", endpoint, "--run", self.run_id]
        if self.credentials is not None:
            sats = ",".join(map(str, self.scenario.survivor_ids()))
            args += ["--secure-dir", self.secret_dir, "--sats", sats]
            args += ["--roles", ",".join(self.nodes.roles())]
        return args

    def start_router(self, endpoint: str) -> Child:
        name = "router" if not self.router_restarts else f"router-{self.router_restarts}"
        return self.spawn(name, self.router_args(endpoint))

    def restart_router(self) -> None:
        """SIGKILL the router and start a new one on the same port at once (Zenoh rebinds;
        every client reconnects by itself, and the plant asks again for what was lost)."""
        for child in self.children:
            if child.router and child.proc.poll() is None:
                child.kill()
        self.router_restarts += 1
        self.start_router(self.endpoint)

    def launch(self, endpoint: str) -> Child:
        self.nodes.write_configs()
        viewer = self.nodes.viewer_args(endpoint)
        if viewer is not None:
            self.spawn("viewer", viewer)
        plant = self.spawn("plant", self.nodes.plant_args(endpoint))
        for name, args in self.nodes.controller_args(endpoint).items():
            self.spawn(name, args)
        return plant

    def stop_all(self, grace_s: float = TERM_GRACE_S) -> None:
        """SIGTERM every live child (the plant first, so it flushes; the router last, so the
        others' last words get through), then SIGKILL stragglers; reap all."""
        self.closing = True  # from now on nothing is injected (a truth still queued, say)
        routers = [c for c in self.children if c.router]
        nodes = sorted(
            (c for c in self.children if c not in routers), key=lambda c: c.name != "plant"
        )
        for group in (nodes, routers):
            for child in group:
                if child.proc.poll() is None:
                    child.proc.send_signal(signal.SIGTERM)
            until = time.monotonic() + grace_s
            for child in group:
                try:
                    child.proc.wait(max(until - time.monotonic(), 0.01))
                except subprocess.TimeoutExpired:
                    child.proc.kill()
                    child.proc.wait()

    def wait_children(self, timeout_s: float, bus: Bus) -> None:
        until = time.monotonic() + timeout_s
        nodes = [c for c in self.children if not c.router]
        while time.monotonic() < until and any(c.proc.poll() is None for c in nodes):
            self.pump(bus, 0.05)

    # Events ----------------------------------------------------------------------------
    def pump(self, bus: Bus, timeout_s: float, progress=None) -> None:
        event = next_event(bus, timeout_s)
        while event is not None:
            tag, _key, data = event
            if tag == "truth":
                msg = bus.decode(data, Truth, "truth")
                if msg is not None and self.first_truth_s is None:
                    self.first_truth_s = time.perf_counter()
                # lockstep: the next step, or a later one (truths lost to a router restart)
                if msg is not None and 0 < msg.step - self.last_truth_step <= MAX_AHEAD:
                    for k in range(self.last_truth_step + 1, msg.step + 1):
                        if progress is not None and k > 0:
                            progress(k - 1)
                        self.inject(k)
                    self.last_truth_step = msg.step
                elif msg is not None and msg.step != self.last_truth_step:  # not a re-ask
                    bus.rejected["truth"] = bus.rejected.get("truth", 0) + 1
            elif tag == "stats":
                msg = bus.decode(data, NodeStats, "stats")
                if msg is not None and _key == keys.stats(self.run_id, msg.role, msg.node):
                    self.stats[f"{msg.role}-{msg.node}"] = msg
                elif msg is not None:  # a node speaks for itself only
                    bus.rejected["stats"] = bus.rejected.get("stats", 0) + 1
            event = next_event(bus, 0.0)

    def inject(self, k: int) -> None:
        """Step k's scheduled agent crashes: SIGKILL the process (the plant no longer senses
        it from k on) and, with a restart, start an anonymous agent at once; it claims the
        orphaned satellite and the plant waits for it at the restart step."""
        if self.closing:
            return
        if k in self.scenario.faults.router_restarts:
            self.restart_router()
        for sat in self.events.crashes_at(k):
            for child in self.children:
                if child.name == f"agent-{sat}" and child.proc.poll() is None:
                    child.kill()
            self.crashed[sat] = k
            crash = self.events.crash_of(sat)
            if crash.restart is not None:
                # secured, each agent's user is bound to its satellite: no claiming
                claim = [] if self.credentials is None else ["--sat", str(sat)]
                claim += ["--from-step", str(crash.restart)]
                args = ["-m", "agents", *claim, *self.nodes.agent_args(self.endpoint)]
                self.spawn(f"agent-{sat}-restarted", args)

    def failed_child(self) -> str | None:
        """A controller (or router) that died with an error while the plant still runs,
        described, or None. A dead viewer is only noted (see watch_viewer)."""
        for child in self.children:
            code = child.proc.poll()
            if child.name in ("plant", "viewer") or child.killed or code in (None, 0):
                continue
            return f"{child.name} exited with status {code} (see {child.log})"
        return None

    def watch_viewer(self) -> None:
        """Note a viewer that failed (a non-zero status, a signal) while the run goes on: one
        warning, and result.json says so. It exits 0 by itself when told the run is over; one
        that stopped recording early is caught by its step count (see run_swarm)."""
        if self.viewer_failure is not None or self.closing:
            return
        for child in self.children:
            code = child.proc.poll()
            if child.name == "viewer" and code not in (None, 0):
                how = f"signal {-code}" if code < 0 else f"status {code}"
                self.viewer_failure = f"exited with {how} (see {child.log})"
                warn("ringmpc swarm", self.viewer_failure)

    def expected_stats(self) -> int:
        viewer_gone = self.viewer_failure is not None
        return sum(
            not c.killed and not c.router and not (c.name == "viewer" and viewer_gone)
            for c in self.children
        )

    # The run ---------------------------------------------------------------------------
    def execute(self, stop: StopFlag, progress=None) -> tuple[str, float]:
        (self.out_dir / "logs").mkdir(parents=True, exist_ok=True)
        self.nodes.viewer = prepare(self.options.viewer, self.out_dir)
        if self.viewer.note:
            print(f"ringmpc swarm: {self.viewer.note}", file=sys.stderr)
        endpoint = self.options.connect
        own = None
        t_start = time.perf_counter()
        if endpoint is None:
            endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
        self.endpoint = endpoint
        try:
            if self.options.connect is None:
                if self.options.secure:
                    roles = self.nodes.roles()
                    self.credentials = RunCredentials(self.scenario.survivor_ids(), roles)
                    self.secret_dir = tempfile.mkdtemp(prefix="ringmpc-users-")
                    self.credentials.write_dictionary(self.secret_dir)
                    own = client_auth(self.credentials, "orchestrator")
                self.start_router(endpoint)
            session = zenoh.open(client_config(endpoint, own))
        except Exception:
            self.stop_all()
            self.forget_secrets()
            raise
        bus = Bus(session)
        status = "failed"
        try:
            bus.subscribe(keys.truth(self.run_id), "truth")
            bus.subscribe(keys.stats_all(self.run_id), "stats")
            self.started_s = time.perf_counter()
            plant = self.launch(endpoint)
            dead = None
            while plant.proc.poll() is None and not stop.stopped and dead is None:
                self.pump(bus, 0.1, progress)
                self.watch_viewer()
                dead = self.failed_child()
            if stop.stopped:
                status = "interrupted"
            elif dead is not None:
                print(f"ringmpc swarm: {dead}; stopping the run", file=sys.stderr)
                status = dead
            else:
                status = "complete" if plant.proc.returncode == 0 else "plant exited with an error"
                until = time.monotonic() + STOP_GRACE_S
                while len(self.stats) < self.expected_stats() and time.monotonic() < until:
                    self.pump(bus, 0.05)
                    self.watch_viewer()
                self.wait_children(max(until - time.monotonic(), 0.0), bus)
        finally:
            self.stop_all()
            self.pump(bus, 0.2)  # stats that stopped nodes sent on their way out
            self.own_counters = bus.counters()
            bus.close()
            if self.options.viewer == "serve" and not stop.stopped:
                keep_serving(self.viewer)
            self.viewer.stop()
            session.close()
            self.forget_secrets()
        return status, time.perf_counter() - t_start

    def forget_secrets(self) -> None:
        if self.secret_dir is not None:
            shutil.rmtree(self.secret_dir, ignore_errors=True)


def swarm_faults(swarm: Swarm, meta: dict) -> dict[int, dict]:
    """Per-satellite fault counters from the agents' reports and the plant's deadline misses."""
    out: dict[int, dict] = {}
    for stats in swarm.stats.values():
        if stats.role == "agent":
            c = stats.counters
            names = ("dropped", "delayed", "plan_shifted", "plan_sensed", "resent")
            row = {k: c.get(k, 0) for k in names}
            row["rejected"] = sum(c.get("rejected", {}).values())
            out[stats.node] = row
    for sat, misses in zip(meta["ids"], meta["deadline_misses"], strict=True):
        out.setdefault(sat, {})["deadline_misses"] = misses
    for sat in swarm.crashed:
        out.setdefault(sat, {})["crashes"] = 1
    for sat in meta["rejoined"]:  # restarted, and answering at its restart step
        out.setdefault(sat, {})["restarts"] = 1
    return out


def messaging_section(swarm: Swarm, meta: dict, wall_s: float) -> dict:
    """Counts from every node, and the plant's per-step wall time."""
    per_node = {name: s.counters for name, s in sorted(swarm.stats.items())}
    total = {"messages_sent": 0, "bytes_sent": 0, "rejected": 0, "plan_timeouts": 0}
    for counters in per_node.values():
        total["messages_sent"] += counters.get("messages_sent", 0)
        total["bytes_sent"] += counters.get("bytes_sent", 0)
        total["rejected"] += sum(counters.get("rejected", {}).values())
        total["plan_timeouts"] += counters.get("plan_timeouts", 0)
    steps = max(meta["steps_completed"], 1)
    walls = np.asarray(meta["step_wall_s"] or [0.0]) * 1e3
    return {
        "run_id": swarm.run_id,
        "endpoint": swarm.endpoint,
        "secure": swarm.credentials is not None,
        "status": meta["status"],
        "steps_completed": meta["steps_completed"],
        "processes": len(swarm.children),
        "router_processes": sum(c.router for c in swarm.children),
        "nodes_reported": len(per_node),
        **total,
        "messages_per_step": total["messages_sent"] / steps,
        "deadline_misses": int(sum(meta["deadline_misses"])),
        "deadline_misses_per_sat": dict(
            zip(map(str, meta["ids"]), meta["deadline_misses"], strict=True)
        ),
        "fallbacks": int(meta.get("fallbacks", 0)),
        "step_wall_ms": {
            "median": float(np.median(walls)),
            "p95": float(np.percentile(walls, 95)),
            "max": float(np.max(walls)),
        },
        "swarm_wall_time_s": wall_s,
        "startup_s": (swarm.first_truth_s - swarm.started_s) if swarm.first_truth_s else None,
        "stepping_s": float(np.sum(meta["step_wall_s"])),
        "nodes": per_node,
        "orchestrator": swarm.own_counters,
    }


def run_swarm(
    scenario: Scenario, out_dir: Path, options: SwarmOptions, progress=None, swarm=None
) -> dict:
    """Run the swarm (``swarm``: a Swarm built by the caller, to watch it) and write the run
    folder; returns result.json's content."""
    out_dir.mkdir(parents=True, exist_ok=True)
    swarm = swarm or Swarm(scenario, out_dir, options)
    with StopFlag() as stop:
        status, wall_s = swarm.execute(stop, progress)
    traces_path = out_dir / "swarm_traces.npz"
    if not traces_path.exists():
        raise SwarmError(f"swarm {status}: the plant wrote no traces (see {out_dir / 'logs'})")
    traces, meta = load_traces(traces_path)
    meta["fallbacks"] = int(np.sum(traces.qp_path == 2))
    faults = swarm_faults(swarm, meta)
    plant = meta.get("counters", {})
    run_faults = {
        "router_restarts": swarm.router_restarts,
        "plant_asked_again": int(plant.get("asked_again", 0)),  # steps published again
        "late_commands": int(plant.get("late_commands", 0)),  # answers that came twice
        "restarts_missed": int(plant.get("restarts_missed", 0)),
    }
    output = RunOutput(
        scenario, scenario.deorbited_ids(), traces, wall_s, meta["rhs_evaluations"], faults,
        run_faults,
    )  # fmt: skip
    viewer_stats = swarm.stats.get("viewer-0")
    logged = viewer_stats.counters.get("truths", 0) if viewer_stats is not None else 0
    expected = meta["steps_completed"] + (status == "complete")  # and the final state
    failure = swarm.viewer_failure
    if failure is None and swarm.options.viewer != "none" and logged < expected:
        failure = f"the recording stopped after {logged} of {expected} steps"
        warn("ringmpc swarm", failure)
    viewer = viewer_report(swarm.options.viewer, failure, logged, expected, swarm.viewer.save_path)
    extra = {
        "messaging": messaging_section(swarm, meta, wall_s),
        "complete": status == "complete",
        "viewer": viewer,
    }
    if stop.stopped:
        extra["interrupted_by"] = signal.Signals(stop.signal).name
    return write_run(out_dir, output, extra)


class SwarmError(RuntimeError):
    pass
