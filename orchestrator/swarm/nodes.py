"""What each process of a swarm is given: its typed configuration file and its command line.

One place decides what the plant, the agents, the central node and the viewer know (an agent:
its controller, never the number of satellites), so the orchestrator's processes and the node
commands (`ringmpc plant|agent|viewer`) hand out the same.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from agents.central_node import CentralNodeConfig
from agents.controllers import CENTMPC, DMPC_IS
from agents.protocol import AgentNodeConfig
from messages.config_file import write_config
from messages.names import Role, ViewerMode
from orchestrator.sim.runner import world_spec
from orchestrator.sim.scenario import Scenario
from orchestrator.viewer.observer import ViewerNodeConfig, ViewerTarget
from plant.node import PlantNodeConfig
from plant.protocol import WorldSpec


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


class SwarmNodes:
    """The run's node configurations (written to DIR/nodes/) and command lines."""

    def __init__(self, scenario: Scenario, out_dir: Path, options: SwarmOptions, run_id: str):
        self.scenario, self.out_dir, self.options, self.run_id = scenario, out_dir, options, run_id
        self.viewer = ViewerTarget(ViewerMode.NONE)  # where the recording goes, once prepared

    # Node configurations: one typed file each, written once per run --------------------
    def world(self) -> WorldSpec:
        observers = (Role.VIEWER,) if self.viewer.mode != ViewerMode.NONE else ()
        spec = world_spec(self.scenario, observers)
        return WorldSpec(**spec | {"observer_grace_s": self.options.observer_grace_s})

    def plant_config(self) -> PlantNodeConfig:
        o = self.options
        traces = str(self.out_dir / "swarm_traces.npz")
        return PlantNodeConfig(self.world(), traces, o.deadline_s, o.ready_s)

    def agent_config(self) -> AgentNodeConfig:
        """What every agent is told. Its plan wait is at most half the plant's deadline: an
        agent that waits past the deadline makes its neighbors wait at the next step, and so
        on round the ring."""
        o = self.options
        return self.scenario.agent_config(plan_wait_s=min(o.plan_wait_s, o.deadline_s / 2))

    def central_config(self) -> CentralNodeConfig:
        s = self.scenario
        return CentralNodeConfig(s.mpc_params(), s.controller.neighbors, s.central_planes())

    def viewer_config(self) -> ViewerNodeConfig:
        v, plans = self.viewer, self.scenario.controller.kind == DMPC_IS
        save = None if v.save_path is None else str(v.save_path)
        return ViewerNodeConfig(self.world(), save, v.grpc_url, plans)

    def config_path(self, role: str) -> Path:
        return self.out_dir / "nodes" / f"{role}.json"

    def write_configs(self) -> None:
        central = self.scenario.controller.kind == CENTMPC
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
        return ["-m", "plant", *self.node_args(endpoint, Role.PLANT)]

    def controller_args(self, endpoint: str) -> dict[str, list[str]]:
        """Command lines of the controllers by process name."""
        s, o = self.scenario, self.options
        if s.controller.kind == CENTMPC:
            return {
                Role.CENTRAL: ["-m", "agents", "--central", *self.node_args(endpoint, Role.CENTRAL)]
            }
        out = {}
        for sat in s.survivor_ids():
            program = o.agent_program.get(sat, ["-m", "agents"])
            out[f"agent-{sat}"] = [*program, "--sat", str(sat), *self.agent_args(endpoint)]
        return out

    def agent_args(self, endpoint: str) -> list[str]:
        """An agent's command line without --sat (a restarted agent claims its satellite)."""
        return self.node_args(endpoint, Role.AGENT)

    def restarted_agent_args(self, endpoint: str, sat: int, from_step: int, bound: bool):
        """A new agent for a crashed satellite, answering from ``from_step``. ``bound`` (a
        secured run: each agent's user is bound to its satellite) names the satellite;
        otherwise it claims the orphan from the plant, as a deployment would."""
        claim = ["--sat", str(sat)] if bound else []
        return ["-m", "agents", *claim, "--from-step", str(from_step), *self.agent_args(endpoint)]

    def router_args(self, endpoint: str, secure_dir: str | None) -> list[str]:
        """The swarm's own router; ``secure_dir``: its user dictionary and access list."""
        args = ["-m", "orchestrator.swarm.router_node", "--listen", endpoint, "--run", self.run_id]
        if secure_dir is not None:
            sats = ",".join(map(str, self.scenario.survivor_ids()))
            args += ["--secure-dir", secure_dir, "--sats", sats, "--roles", ",".join(self.roles())]
        return args

    def viewer_args(self, endpoint: str) -> list[str] | None:
        if self.viewer.mode == ViewerMode.NONE:
            return None
        return ["-m", "orchestrator.viewer.node", *self.node_args(endpoint, Role.VIEWER)]

    def roles(self) -> tuple[str, ...]:
        brain = Role.CENTRAL if self.scenario.controller.kind == CENTMPC else Role.AGENT
        return (Role.PLANT, brain, Role.VIEWER, Role.ORCHESTRATOR)
