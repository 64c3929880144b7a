"""`ringmpc plant | agent | viewer`: one node of a swarm, from a scenario file.

For deployments where the orchestrator does not spawn the processes (containers, several
hosts): every node gets the scenario file, the run id and the router's endpoint; an agent
started without --sat claims a satellite from the plant.
"""

from __future__ import annotations

from pathlib import Path

from ringmpc.agents.registry import controller_spec
from ringmpc.messages.names import Role, ViewerMode
from ringmpc.orchestrator.cli.argtypes import at_least, endpoint, integer, seconds

ROLES = (Role.PLANT, Role.AGENT, Role.VIEWER)


def add_node_parsers(sub) -> None:
    for role, text in (
        (Role.PLANT, "the plant node: clock, truth and the dynamics of every satellite"),
        (Role.AGENT, "one spacecraft node (claims a satellite when --sat is not given)"),
        (Role.VIEWER, "the Rerun recorder node"),
    ):
        p = sub.add_parser(role, help=text)
        p.add_argument("--scenario", type=Path, required=True, metavar="FILE.toml")
        p.add_argument("--run", required=True, help="run id shared by every node of the swarm")
        p.add_argument("--connect", type=endpoint, required=True, metavar="tcp/HOST:PORT")
        if role == Role.AGENT:
            who = p.add_mutually_exclusive_group()
            who.add_argument("--sat", type=integer, metavar="ID", help="default: claim one")
            who.add_argument(
                "--agents", type=at_least(1), default=1, metavar="K",
                help="claim up to K satellites and fly each as its own agent in this one "
                "process (an agent host, docs/DEPLOY.md)",
            )  # fmt: skip
        else:
            p.add_argument("--out", type=Path, required=True, metavar="DIR")
        if role in (Role.PLANT, Role.AGENT):
            p.add_argument(
                "--deadline-s", type=seconds(3600.0), default=30.0, metavar="S",
                help="the plant's wait for a step's commands; give every node the same (an "
                "agent waits for its neighbors' plans at most half of it)",
            )  # fmt: skip
        if role == Role.PLANT:
            p.add_argument("--ready-s", type=seconds(86_400.0), default=600.0, metavar="S")
            p.add_argument("--expect-viewer", action="store_true", help="wait for a viewer too")
        p.set_defaults(func=cmd_node, role=role)


def scenario_and_run(args):
    """--scenario loaded and --run checked; raises ScenarioError naming the option."""
    from ringmpc.messages import keys
    from ringmpc.orchestrator.scenario import ScenarioError, load_scenario

    scenario = load_scenario(args.scenario)
    try:
        return scenario, keys.check_run(args.run)
    except ValueError as exc:
        raise ScenarioError(f"--run: {exc}") from None


def cmd_node(args) -> int:
    """The node's typed configuration, built from the scenario as the swarm builds it."""
    from ringmpc.messages.blas import keep_one_blas_thread
    from ringmpc.orchestrator.scenario import build
    from ringmpc.orchestrator.swarm.nodes import SwarmNodes, SwarmOptions

    keep_one_blas_thread()  # as every node the swarm starts: the same numbers, bit for bit

    scenario, run = scenario_and_run(args)
    out = getattr(args, "out", None) or Path(".")
    viewer = (
        ViewerMode.SAVE
        if args.role == Role.VIEWER or getattr(args, "expect_viewer", False)
        else ViewerMode.NONE
    )
    options = SwarmOptions(
        deadline_s=getattr(args, "deadline_s", 30.0),
        ready_s=getattr(args, "ready_s", 600.0),
        viewer=viewer,
    )
    nodes = SwarmNodes(build(scenario), out, options, run)
    if args.role == Role.PLANT:
        out.mkdir(parents=True, exist_ok=True)
        from ringmpc.plant.node import run_plant

        return run_plant(nodes.plant_config(), run, args.connect)
    if args.role == Role.VIEWER:
        out.mkdir(parents=True, exist_ok=True)
        from ringmpc.orchestrator.viewer.node import run_viewer
        from ringmpc.orchestrator.viewer.observer import ViewerTarget

        nodes.viewer = ViewerTarget(ViewerMode.SAVE, save_path=out / "recording.rrd")
        return run_viewer(nodes.viewer_config(), run, args.connect)
    if controller_spec(
        scenario.controller.kind
    ).central:  # the one controller is the ground station
        from ringmpc.agents.central_node import run_central

        return run_central(nodes.central_config(), run, args.connect)
    if args.agents > 1:
        from ringmpc.agents.host_node import run_host

        return run_host(nodes.agent_config(), run, args.connect, count=args.agents)
    from ringmpc.agents.node import run_agent

    return run_agent(nodes.agent_config(), run, args.connect, args.sat, None)
