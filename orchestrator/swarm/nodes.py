"""What each process of a swarm is given: its typed configuration file and its command line.

One place decides what the plant, the agents, the central node and the viewer know (an agent:
its controller, never the number of satellites), so the orchestrator's processes and the node
commands (`ringmpc plant|agent|viewer`) hand out the same.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path

from ringmpc.agents.configs import AgentNodeConfig, CentralNodeConfig
from ringmpc.agents.registry import controller_spec
from ringmpc.messages.config_file import write_config
from ringmpc.messages.names import Exchange, Role, ViewerMode
from ringmpc.orchestrator.scenario import Built, Scenario
from ringmpc.orchestrator.swarm.faults import held_steps
from ringmpc.orchestrator.viewer.observer import ViewerNodeConfig, ViewerTarget
from ringmpc.plant.spec import PlantNodeConfig, WorldSpec


@dataclass
class SwarmOptions:
    connect: str | None = None  # external router endpoint; None = run one here
    deadline_s: float = 30.0  # plant: wait for commands, per step
    plan_wait_s: float = 10.0  # agents: wait for neighbors' plans, per step
    ready_s: float = 120.0  # plant: wait for every controller's token
    # tests: per satellite, the program to run instead of ``-m agents`` (a fault injected from
    # outside the production agent, e.g. ["-m", "tests.silent_agent", "2"])
    agent_program: dict = field(default_factory=dict)
    viewer: str = ViewerMode.SAVE  # none | save | spawn | serve (see orchestrator.viewer.observer)
    secure: bool = False  # per-run Zenoh users and an access-control list (messages.security)
    observer_grace_s: float = 10.0  # plant: wait for the viewer's token after the controllers'
    # agents hosted per process (agents/host_node.py): 1 is every spacecraft its own process
    agents_per_process: int = 1
    # Zenoh routers in a mesh on loopback, one per simulated host; the agents spread over them
    # (a shell plane by plane, a ring in blocks), the plant and the viewer on the first
    hosts: int = 1
    # the hosts as Linux network namespaces on a bridge (orchestrator/swarm/netns.py), each
    # router on its host's own address, every node in its host's namespace (root only)
    netns: bool = False


DEAD_LINK_S = 1.0  # a mesh's routers close a link whose sends stay blocked this long
MAX_HOSTS = 64  # routers in a mesh: each peers with every other (H (H - 1) / 2 links)
FILES_PER_PROCESS = 3  # the orchestrator's open files per child (its log, pipes): under
# `ulimit -n`, the paper's 38 processes ran with 100 and not with 80
FILES_BASE = 32


def open_files_needed(survivors: int, options: SwarmOptions) -> int:
    """The orchestrator's open files a swarm of ``survivors`` needs, about."""
    processes = -(-survivors // options.agents_per_process) + options.hosts + 3  # plant,
    # viewer, central or spare
    return FILES_BASE + FILES_PER_PROCESS * processes


def make_room_for_files(needed: int) -> str | None:
    """Raise this process's soft limit of open files to ``needed`` (its children inherit
    it) if the hard limit allows: None; else why not, one line."""
    import resource

    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft == resource.RLIM_INFINITY or soft >= needed:
        return None
    if hard != resource.RLIM_INFINITY and hard < needed:
        return (f"open files: the swarm needs about {needed} (the orchestrator holds "
                f"{FILES_PER_PROCESS} a process), the limit is {hard} (ulimit -Hn): raise it or "
                "use --agents-per-process")  # fmt: skip
    resource.setrlimit(resource.RLIMIT_NOFILE, (needed, hard))
    return None


HOST_FAULTS = ("host_outages", "host_unplugs", "host_router_restarts", "host_delays")


def host_fault_conflict(scenario: Scenario, options: SwarmOptions) -> str | None:
    """Why the network faults between hosts cannot run with these options, or None."""
    f = scenario.faults
    named = [name for name in HOST_FAULTS if getattr(f, name)]
    if not named:
        return None
    if not options.netns:
        return f"faults.{named[0]}: faults of the network between hosts need --netns-hosts"
    for name in named:
        for row in getattr(f, name):
            if row[0] >= options.hosts:
                return (f"faults.{name}: host {int(row[0])} does not exist (--netns-hosts "
                        f"{options.hosts}: hosts 0..{options.hosts - 1}), got {row}")  # fmt: skip
    if f.host_delays:
        from ringmpc.orchestrator.swarm.netns import netem_available

        if not netem_available():
            return ("faults.host_delays: tc netem is not available on this machine (no "
                    "sch_netem in the kernel): a delay cannot be injected here")  # fmt: skip
    return None


def swarm_conflict(
    scenario: Scenario, options: SwarmOptions, survivors: int | None = None
) -> str | None:
    """Why these options cannot run this scenario as a swarm, as a one-line error, or None.
    A secured agent is its process's Zenoh user. (A crash kills a process: the agents the
    schedule crashes are hosted alone, see :meth:`SwarmNodes.agent_groups`.) Every count is
    bounded by what the run can use, before anything starts. ``survivors``: the ring's count
    when the caller has it built."""
    if survivors is None:
        survivors = len(scenario.survivor_ids())
    if options.agents_per_process > survivors:
        return (f"--agents-per-process: at most {survivors} (the survivors, all in one "
                f"process), got {options.agents_per_process}")  # fmt: skip
    hosts_max = min(MAX_HOSTS, -(-survivors // options.agents_per_process))
    if options.hosts > hosts_max:
        return (f"--hosts: at most {hosts_max} for this run (a host needs an agent process: "
                f"{survivors} survivors, {options.agents_per_process} a process; a mesh of at "
                f"most {MAX_HOSTS} routers), got {options.hosts}")  # fmt: skip
    room = make_room_for_files(open_files_needed(survivors, options))
    if room is not None:
        return room
    if options.netns:
        from ringmpc.orchestrator.swarm.netns import available

        why = available()
        if why is not None:
            return f"--netns-hosts: {why}"
        if options.connect:
            return "--netns-hosts: runs its own routers in the namespaces, drop --connect"
        if options.secure:
            return "--netns-hosts: --secure needs the one router of --hosts 1"
    host_faults = host_fault_conflict(scenario, options)
    if host_faults is not None:
        return host_faults
    if options.hosts > 1:
        if options.connect:
            return "--hosts: runs its own mesh of routers, drop --connect"
        if scenario.faults.router_restarts:
            return "--hosts: router restarts need the one router of --hosts 1"
        if options.secure:
            return "--hosts: --secure needs the one router of --hosts 1"
        if controller_spec(scenario.controller.kind).central:
            return f"--hosts: {scenario.controller.kind} has one ground station, nothing to spread"
    if options.agents_per_process == 1:
        return None
    if controller_spec(scenario.controller.kind).central:
        return (
            f"--agents-per-process: {scenario.controller.kind} has no agents (one ground "
            "station), drop it"
        )
    if options.secure:
        return "--agents-per-process: --secure binds each agent's process to its satellite; use 1"
    return None


class SwarmNodes:
    """The run's node configurations (written to DIR/nodes/) and command lines."""

    def __init__(self, run: Built, out_dir: Path, options: SwarmOptions, run_id: str):
        self.run, self.scenario = run, run.scenario
        self.out_dir, self.options, self.run_id = out_dir, options, run_id
        self.viewer = ViewerTarget(ViewerMode.NONE)  # where the recording goes, once prepared
        self.hosted: dict[str, int] = {}  # agent host process name -> agents it runs
        self.endpoints: list[str] = []  # the routers of a mesh (--hosts), the first the plant's

    # Node configurations: one typed file each, written once per run --------------------
    def world(self) -> WorldSpec:
        observers = (Role.VIEWER,) if self.viewer.mode != ViewerMode.NONE else ()
        grace_s = self.options.observer_grace_s
        return replace(self.run.world, observers=observers, observer_grace_s=grace_s)

    def plant_config(self) -> PlantNodeConfig:
        o = self.options
        traces = str(self.out_dir / "swarm_traces.npz")
        alone = o.agents_per_process == 1  # a live crash's SIGKILL kills its agent alone
        holds = held_steps(self.run.scenario.faults) if o.netns else ()
        return PlantNodeConfig(self.world(), traces, o.deadline_s, o.ready_s, alone, holds)

    def agent_config(self) -> AgentNodeConfig:
        """What every agent is told. Its plan wait is at most half the plant's deadline: an
        agent that waits past the deadline makes its neighbors wait at the next step, and so
        on round the ring."""
        o = self.options
        return replace(self.run.agent, plan_wait_s=min(o.plan_wait_s, o.deadline_s / 2))

    def central_config(self) -> CentralNodeConfig:
        return self.run.central

    def viewer_config(self) -> ViewerNodeConfig:
        v, plans = self.viewer, self.run.spec.exchange == Exchange.PLANS
        save = None if v.save_path is None else str(v.save_path)
        rounds = int(self.run.spec.exchange == Exchange.ROUNDS)
        return ViewerNodeConfig(self.world(), save, v.grpc_url, plans, self.run.links, rounds)

    def config_path(self, role: str) -> Path:
        return self.out_dir / "nodes" / f"{role}.json"

    def write_configs(self) -> None:
        central = self.run.spec.central
        configs = {Role.PLANT: self.plant_config()}
        configs |= {Role.CENTRAL: self.central_config()} if central else {}
        configs |= {} if central else {Role.AGENT: self.agent_config()}
        configs |= (
            {Role.VIEWER: self.viewer_config()} if self.viewer.mode != ViewerMode.NONE else {}
        )
        for role, config in configs.items():
            write_config(self.config_path(role), config)

    # Command lines: the shared node options, and an identity ---------------------------
    def node_args(self, endpoint: str, role: str) -> list[str]:
        config = str(self.config_path(role))
        return ["--run", self.run_id, "--connect", endpoint, "--config", config]

    def plant_args(self, endpoint: str) -> list[str]:
        return ["-m", "ringmpc.plant", *self.node_args(endpoint, Role.PLANT)]

    def controller_args(self, endpoint: str) -> dict[str, list[str]]:
        """Command lines of the controllers by process name."""
        o = self.options
        if self.run.spec.central:
            return {
                Role.CENTRAL: [
                    "-m",
                    "ringmpc.agents",
                    "--central",
                    *self.node_args(endpoint, Role.CENTRAL),
                ]
            }
        out = {}
        if o.agents_per_process == 1:
            for sat in self.run.survivors:
                out[f"agent-{sat}"] = self._one_agent(sat, endpoint)
            return out
        for group in self.agent_groups():
            if group[0] in self.crashing:  # alone, under the name the fault injector kills
                out[f"agent-{group[0]}"] = self._one_agent(group[0], endpoint)
                continue
            name = f"agents-{group[0]}-{group[-1]}"
            sats = ",".join(map(str, group))
            where = self.endpoint_of(group[0], endpoint)
            out[name] = ["-m", "ringmpc.agents", "--sats", sats, *self.agent_args(where)]
            self.hosted[name] = len(group)
        return out

    def _one_agent(self, sat: int, endpoint: str) -> list[str]:
        program = self.options.agent_program.get(sat, ["-m", "ringmpc.agents"])
        return [*program, "--sat", str(sat), *self.agent_args(self.endpoint_of(sat, endpoint))]

    @cached_property
    def crashing(self) -> frozenset[int]:
        """The satellites whose agent the schedule crashes."""
        return frozenset(c.sat for c in self.run.events.crashes)

    def host_of(self, sat: int) -> int:
        """The simulated host (router) of satellite ``sat``'s agent: a shell's planes in turn,
        a ring's survivors in blocks."""
        hosts, s = self.options.hosts, self.scenario
        if hosts == 1:
            return 0
        if s.shell.planes > 1:
            return int(self.run.shell.plane_of([sat])[0]) % hosts
        return self.ring_positions[sat] * hosts // len(self.ring_positions)

    def carried_by(self, host: int) -> tuple[int, ...]:
        """The satellites whose agents connect through host ``host``'s router (with one
        router: every survivor's; CentMPC's station flies them all through the first)."""
        if controller_spec(self.scenario.controller.kind).central:
            return tuple(self.run.survivors) if host == 0 else ()
        return tuple(sat for sat in self.run.survivors if self.host_of(sat) == host)

    @cached_property
    def ring_positions(self) -> dict[int, int]:
        """Each survivor's place in id order, drawn once (not per satellite asked about)."""
        return {sat: k for k, sat in enumerate(self.run.survivors)}

    def endpoint_of(self, sat: int, default: str) -> str:
        return self.endpoints[self.host_of(sat)] if self.endpoints else default

    def agent_groups(self) -> list[list[int]]:
        """The survivors host by host, in id order within (plane by plane in a shell),
        ``agents_per_process`` to a process; a host's last may have fewer. An agent the
        schedule crashes has a process of its own, so that the SIGKILL kills it alone."""
        k = self.options.agents_per_process
        by_host: dict[int, list[int]] = {}
        for sat in self.run.survivors:
            if sat not in self.crashing:
                by_host.setdefault(self.host_of(sat), []).append(sat)
        groups = [
            ids[i : i + k] for _, ids in sorted(by_host.items()) for i in range(0, len(ids), k)
        ]
        return groups + [[sat] for sat in sorted(self.crashing)]

    def agent_args(self, endpoint: str) -> list[str]:
        """An agent's command line without --sat (a restarted agent claims its satellite)."""
        return self.node_args(endpoint, Role.AGENT)

    def restarted_agent_args(self, endpoint: str, sat: int, from_step: int, bound: bool):
        """A new agent for a crashed satellite, answering from ``from_step``. ``bound`` (a
        secured run: each agent's user is bound to its satellite) names the satellite;
        otherwise it claims the orphan from the plant, as a deployment would."""
        claim = ["--sat", str(sat)] if bound else []
        where = self.endpoint_of(sat, endpoint)
        return [
            "-m",
            "ringmpc.agents",
            *claim,
            "--from-step",
            str(from_step),
            *self.agent_args(where),
        ]

    def router_args(self, endpoint: str, secure_dir: str | None, peers=()) -> list[str]:
        """The swarm's own router; ``secure_dir``: its user dictionary and access list;
        ``peers``: the routers it joins (a mesh)."""
        args = [
            "-m",
            "ringmpc.orchestrator.swarm.router_node",
            "--listen",
            endpoint,
            "--run",
            self.run_id,
        ]
        for peer in peers:
            args += ["--peer", peer]
        if self.options.hosts > 1 and secure_dir is None:  # a mesh: a dead host not for long
            args += ["--dead-link-s", f"{DEAD_LINK_S:g}"]
        if secure_dir is not None:
            sats = ",".join(map(str, self.run.survivors))
            args += ["--secure-dir", secure_dir, "--sats", sats, "--roles", ",".join(self.roles())]
        return args

    def viewer_args(self, endpoint: str) -> list[str] | None:
        if self.viewer.mode == ViewerMode.NONE:
            return None
        return ["-m", "ringmpc.orchestrator.viewer.node", *self.node_args(endpoint, Role.VIEWER)]

    def roles(self) -> tuple[str, ...]:
        brain = Role.CENTRAL if self.run.spec.central else Role.AGENT
        return (Role.PLANT, brain, Role.VIEWER, Role.ORCHESTRATOR, Role.OPERATOR)
