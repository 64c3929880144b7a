"""`ringmpc` command line. Bad input: one line on stderr naming the option, exit status 2."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from agents.kinds import CONTROLLERS, COOP_EDGES, STALE_PLANS
from messages.links import LOSS_MODELS
from messages.names import Exit, ViewerMode
from messages.node_args import run_id
from orchestrator.cli.argtypes import (
    at_least,
    crash_spec,
    deorbit_spec,
    endpoint,
    id_list,
    int_tuple,
    integer,
    number,
    seconds,
)
from orchestrator.cli.credentials import add_credentials_parser
from orchestrator.cli.nodes import add_node_parsers
from orchestrator.cli.parsing import OneLineParser
from orchestrator.cli.preflight import check_out_dir, check_reachable
from orchestrator.cli.sweep import add_links_parser, add_report_parser, add_sweep_parser
from orchestrator.sim.scenario import Scenario, ScenarioError, load_scenario


def add_scenario_options(p: argparse.ArgumentParser) -> None:
    """The options shared by `run` and `swarm` (defaults: the paper's Table 1)."""
    p.add_argument("--controller", choices=CONTROLLERS, help="default: dmpc-is")
    p.add_argument("--neighbors", type=integer, metavar="P", help="even, default 2")
    p.add_argument(
        "--iterations", type=at_least(1), metavar="K",
        help="dmpc-coop: neighbor exchanges per step at most, default 10",
    )  # fmt: skip
    p.add_argument(
        "--tolerance", type=number, metavar="RAD",
        help="dmpc-coop: residual that ends a step's exchanges early, default 0 (off)",
    )  # fmt: skip
    p.add_argument(
        "--coop-rho", type=number, metavar="RHO",
        help="dmpc-coop: the ADMM penalty, default 0 (sqrt(w_theta / gamma))",
    )  # fmt: skip
    p.add_argument(
        "--coop-relax", type=number, metavar="A",
        help="dmpc-coop: over-relaxation of the ADMM edge updates, in (0, 2), default 1.8",
    )  # fmt: skip
    p.add_argument(
        "--coop-drift", type=number, metavar="G",
        help="dmpc-coop: share of each edge's predicted drift a step starts with, 0..1, "
        "default 0 (off); 0.6 pays at p = 2 only (docs/COOPERATIVE.md)",
    )  # fmt: skip
    p.add_argument(
        "--coop-drift-filter", type=number, metavar="ETA",
        help="dmpc-coop: weight of the newest step's change in that prediction, default 0.1",
    )  # fmt: skip
    p.add_argument("--sats", type=at_least(2), metavar="N", help="default 40")
    group = p.add_mutually_exclusive_group()
    group.add_argument(
        "--deorbit", type=at_least(0), metavar="K", help="default 5, drawn from --seed"
    )
    group.add_argument("--deorbit-ids", type=id_list, metavar="I,J,...", help="explicit ids")
    p.add_argument("--seed", type=integer, metavar="S", help="scenario draw seed, default 0")
    p.add_argument("--steps", type=at_least(1), metavar="STEPS", help="default 400")
    p.add_argument("--link-drop", type=number, metavar="P", help="faults.link_drop, 0..1")
    p.add_argument(
        "--link-loss", choices=LOSS_MODELS,
        help="faults.link_loss: independent drops (default) or gilbert-elliott bursts",
    )  # fmt: skip
    p.add_argument(
        "--link-burst", type=number, metavar="STEPS",
        help="faults.link_burst_steps: gilbert-elliott mean burst, default 5",
    )  # fmt: skip
    p.add_argument(
        "--link-delay", type=at_least(0), metavar="STEPS", help="faults.link_delay_steps"
    )
    p.add_argument(
        "--max-plan-age", type=at_least(0), metavar="STEPS",
        help="faults.max_plan_age: steps a late plan is still used, default 3",
    )  # fmt: skip
    p.add_argument(
        "--coop-edges", choices=COOP_EDGES,
        help="dmpc-coop: an edge's state is its holder's (default) or each end's own",
    )  # fmt: skip
    p.add_argument(
        "--stale-plans", choices=STALE_PLANS,
        help="dmpc-is: a late plan held (the paper, default) or extrapolated (docs/LINKS.md)",
    )  # fmt: skip
    p.add_argument(
        "--extrapolate-steps", type=at_least(0), metavar="STEPS",
        help="--stale-plans extrapolate: steps past a plan's end moved on at most, then held "
        "(default 0: no limit; 10 under bursty loss, docs/LINKS.md)",
    )  # fmt: skip
    p.add_argument(
        "--trend-steps", type=at_least(2), metavar="STEPS",
        help="--stale-plans extrapolate: a neighbor's terminal trend is measured over at "
        "least this many steps (default 2; 16 under bursty loss, docs/LINKS.md)",
    )  # fmt: skip
    p.add_argument(
        "--link-cut", type=int_tuple("4", "SENDER,RECEIVER,FIRST,LAST"), action="append",
        metavar="S,R,FIRST,LAST", help="faults.link_cuts: S -> R is cut in those steps",
    )  # fmt: skip
    p.add_argument(
        "--partition", type=int_tuple("3+", "FIRST,LAST,ID[,ID...]"), action="append",
        metavar="FIRST,LAST,ID,...", help="faults.partitions: the ids are cut off from the rest",
    )  # fmt: skip
    p.add_argument(
        "--crash", type=crash_spec, action="append", metavar="SAT@STEP[:RESTART]",
        help="faults.crashes: the agent of SAT dies at STEP (and a new one answers from "
        "RESTART); repeatable",
    )  # fmt: skip
    p.add_argument(
        "--deorbit-at", type=deorbit_spec, action="append", metavar="SAT@STEP",
        help="faults.deorbits: SAT leaves the ring at STEP; repeatable",
    )  # fmt: skip
    p.add_argument("--out", type=Path, metavar="DIR", help="run folder, default runs/<controller>")
    p.add_argument(
        "--scenario", type=Path, metavar="FILE.toml", help="scenario file; flags override it"
    )
    p.add_argument(
        "--dry-run", action="store_true",
        help="check every input (scenario, --out, --connect) and exit; start and write nothing",
    )  # fmt: skip


# Flag -> scenario field, for every flag that sets one field as given: applied by
# scenario_from_args, and named with the field in any error about it (_flag_name).
FIELD_OF_FLAG = {
    "--sats": "ring.satellites",
    "--seed": "ring.seed",
    "--controller": "controller.kind",
    "--neighbors": "controller.neighbors",
    "--iterations": "controller.iterations",
    "--tolerance": "controller.tolerance",
    "--coop-rho": "controller.rho",
    "--coop-relax": "controller.relax",
    "--coop-edges": "controller.coop_edges",
    "--coop-drift": "controller.coop_drift",
    "--coop-drift-filter": "controller.coop_drift_filter",
    "--stale-plans": "controller.stale_plans",
    "--extrapolate-steps": "controller.extrapolate_steps",
    "--trend-steps": "controller.trend_steps",
    "--steps": "run.steps",
    "--link-drop": "faults.link_drop",
    "--link-loss": "faults.link_loss",
    "--link-burst": "faults.link_burst_steps",
    "--link-delay": "faults.link_delay_steps",
    "--max-plan-age": "faults.max_plan_age",
    "--link-cut": "faults.link_cuts",
    "--partition": "faults.partitions",
    "--crash": "faults.crashes",
    "--deorbit-at": "faults.deorbits",
    "--router-restart": "faults.router_restarts",  # swarm only
}
_FLAG_FOR_FIELD = {field: flag for flag, field in FIELD_OF_FLAG.items()} | {
    "ring.deorbit_ids": "--deorbit-ids",
    "ring.deorbit": "--deorbit",
}


def scenario_from_args(args) -> Scenario:
    """Scenario file (or defaults) with the given flags applied; raises ScenarioError."""
    scenario = load_scenario(args.scenario) if args.scenario else Scenario()
    changes: dict[str, dict] = {"ring": {}, "controller": {}, "run": {}, "faults": {}}
    for flag, dotted in FIELD_OF_FLAG.items():
        value = getattr(args, flag[2:].replace("-", "_"), None)
        if value is not None:
            section, name = dotted.split(".")
            changes[section][name] = value
    if args.deorbit is not None:  # the two ways to say who is deorbited exclude each other
        changes["ring"] |= {"deorbit": args.deorbit, "deorbit_ids": []}
    if args.deorbit_ids is not None:
        changes["ring"] |= {"deorbit_ids": args.deorbit_ids, "deorbit": len(args.deorbit_ids)}
    try:
        for section, values in changes.items():
            if values:
                scenario = scenario.replace(section, **values)
    except ScenarioError as exc:
        raise ScenarioError(_flag_name(str(exc))) from None
    return scenario


def _flag_name(message: str) -> str:
    """Name the flag as well as the field, since the user typed the flag."""
    for fieldname, flag in _FLAG_FOR_FIELD.items():
        if message.startswith(fieldname + ":"):
            return f"{flag} ({fieldname}){message[len(fieldname) :]}"
    return message


def default_out(scenario: Scenario, verb: str) -> Path:
    c = scenario.controller
    return Path("runs") / f"{verb}-{c.kind}-p{c.neighbors}-seed{scenario.ring.seed}"


def dry_run(verb: str, scenario: Scenario, out_dir: Path) -> int:
    """--dry-run: every input checked, what would run said, nothing started or written."""
    r, c = scenario.ring, scenario.controller
    print(
        f"ringmpc {verb}: valid; would run {c.kind} (p = {c.neighbors}) on "
        f"{len(scenario.survivor_ids())} of {r.satellites} satellites for {scenario.run.steps} "
        f"steps into {out_dir}"
    )
    return Exit.OK


def cmd_run(args) -> int:
    from orchestrator.cli.progress import step_progress
    from orchestrator.sim.results import human_summary, write_run
    from orchestrator.sim.runner import run_in_process
    from orchestrator.viewer.observer import keep_serving, viewer_report

    scenario = scenario_from_args(args)
    out_dir = args.out or default_out(scenario, "run")
    check_out_dir(out_dir)
    if args.dry_run:
        return dry_run("run", scenario, out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    view, target = open_view(args.viewer, scenario, out_dir)
    try:
        with step_progress(scenario.run.steps, "run") as tick:
            output = run_in_process(scenario, progress=tick, view=view)
    finally:
        if view is not None:
            view.close()
    steps_logged, failure = (0, None) if view is None else (view.steps_logged, view.failure)
    report = viewer_report(
        args.viewer, failure, steps_logged, scenario.run.steps + 1, target.save_path
    )
    result = write_run(out_dir, output, {"viewer": report})
    print(human_summary(result))
    recorded = f", {target.save_path.name}" if target.save_path and failure is None else ""
    print(f"  wrote            {out_dir}/result.json, traces.csv{recorded}")
    if failure is None:
        keep_serving(target)
    target.stop()
    return 0


def open_view(mode: str, scenario: Scenario, out_dir: Path):
    """(GuardedView or None, ViewerTarget) for ``--viewer``; imports Rerun only when used.
    A viewer that cannot start is a warning and a failed GuardedView, never a failed run."""
    from orchestrator.viewer.observer import GuardedView, prepare

    (out_dir / "logs").mkdir(exist_ok=True)
    target = prepare(mode, out_dir)
    if target.note:
        print(f"ringmpc: {target.note}", file=sys.stderr)
    if mode == ViewerMode.NONE:
        return None, target
    try:
        from orchestrator.viewer.ring_view import RingLogger, open_recording

        rec = open_recording(f"run-{out_dir.name}", target.save_path, target.grpc_url)
    except Exception as exc:  # Rerun missing or broken, an unwritable recording path
        return GuardedView.failed(f"{type(exc).__name__}: {exc}"), target
    view = GuardedView(
        RingLogger(rec, scenario.reference_orbit(), scenario.controller.dt_s, scenario.walker())
    )
    view.log_static(scenario.ring.satellites, scenario.survivor_ids(), scenario.deorbited_ids())
    return view, target


def cmd_view(args) -> int:
    """Open a saved recording: the native viewer, or with --web the web viewer on loopback."""
    import os
    import subprocess

    from orchestrator.viewer.observer import RECORDING, rerun_cli

    path = args.dir / RECORDING if args.dir.is_dir() else args.dir
    if not path.is_file():
        raise ScenarioError(f"DIR: no recording at {path} (run with --viewer save)")
    cli = rerun_cli()
    if cli is None:
        raise ScenarioError("no rerun viewer executable found (pip install rerun-sdk)")
    if args.web:
        cmd = [cli, "--web-viewer", "--bind", "127.0.0.1", str(path)]
    elif not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        print(f"ringmpc view: no display for the native viewer; try: ringmpc view {args.dir} --web")
        return Exit.FAILED
    else:
        cmd = [cli, str(path)]
    return subprocess.call(cmd)


def cmd_swarm(args) -> int:
    from orchestrator.cli.progress import step_progress
    from orchestrator.swarm.nodes import swarm_conflict
    from orchestrator.swarm.supervisor import (
        Swarm,
        SwarmError,
        SwarmInterrupted,
        SwarmOptions,
        run_swarm,
    )

    scenario = scenario_from_args(args)
    out_dir = args.out or default_out(scenario, "swarm")
    if args.secure and args.connect:
        raise ScenarioError(
            "--secure: needs the swarm's own router (an external router has its own users; "
            "see docs/DEPLOY.md), drop --connect"
        )
    if args.connect and scenario.faults.router_restarts:
        raise ScenarioError("--router-restart: needs the swarm's own router, drop --connect")
    options = SwarmOptions(
        connect=args.connect, deadline_s=args.deadline_s, viewer=args.viewer, secure=args.secure,
        agents_per_process=args.agents_per_process, hosts=args.hosts,
    )  # fmt: skip
    conflict = swarm_conflict(scenario, options)
    if conflict:
        raise ScenarioError(conflict)
    check_out_dir(out_dir)
    if args.connect:
        check_reachable(args.connect, args.connect_timeout_s)
    if args.dry_run:
        return dry_run("swarm", scenario, out_dir)
    try:
        with step_progress(scenario.run.steps, "swarm") as tick:
            swarm = Swarm(scenario, out_dir, options, run_id=args.run, commanded_s=args.started_s)
            result = run_swarm(scenario, out_dir, options, progress=tick, swarm=swarm)
    except SwarmInterrupted as exc:
        print(f"ringmpc swarm: {exc} before the first step; nothing to write", file=sys.stderr)
        return Exit.TERMINATED if str(exc) == "SIGTERM" else Exit.INTERRUPTED
    except SwarmError as exc:
        print(f"ringmpc swarm: error: {exc}", file=sys.stderr)
        return Exit.FAILED
    from orchestrator.sim.results import human_summary  # loaded with the swarm's supervisor

    msg = result["messaging"]
    print(human_summary(result))
    print(
        f"  swarm            {msg['processes']} processes, {msg['messages_per_step']:.0f} messages"
        f"/step, step wall median {msg['step_wall_ms']['median']:.1f} ms, "
        f"{msg['deadline_misses']} deadline misses, status {msg['status']}"
    )
    recorded = ", recording.rrd" if args.viewer != ViewerMode.NONE else ""
    print(f"  wrote            {out_dir}/result.json, traces.csv{recorded}, logs/")
    if not result.get("complete", False):
        by = result.get("interrupted_by")
        return (
            Exit.FAILED if by is None else Exit.TERMINATED if by == "SIGTERM" else Exit.INTERRUPTED
        )
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="ringmpc", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser)
    run = sub.add_parser("run", help="simulate a scenario in this process")
    add_scenario_options(run)
    run.add_argument(
        "--viewer", choices=list(ViewerMode), default=ViewerMode.NONE, help="default: none"
    )
    run.set_defaults(func=cmd_run)
    swarm = sub.add_parser("swarm", help="every spacecraft its own process, over Zenoh")
    add_scenario_options(swarm)
    swarm.add_argument(
        "--connect", type=endpoint, metavar="tcp/HOST:PORT",
        help="use this Zenoh router instead of running one on loopback",
    )  # fmt: skip
    swarm.add_argument(
        "--run", type=run_id, metavar="ID",
        help="the run id (key prefix) to use, e.g. for a client that joins (docs/PROTOCOL.md)",
    )  # fmt: skip
    swarm.add_argument(
        "--connect-timeout-s", type=seconds(600.0), default=5.0, metavar="S",
        help="with --connect: how long the router may take to accept us (default 5)",
    )  # fmt: skip
    swarm.add_argument(
        "--deadline-s", type=seconds(3600.0), default=30.0, metavar="S",
        help="plant waits this long for a step's commands (missing = zero thrust)",
    )  # fmt: skip
    swarm.add_argument(
        "--viewer", choices=list(ViewerMode), default=ViewerMode.SAVE, help="default: save"
    )
    swarm.add_argument(
        "--router-restart", type=at_least(1), action="append", metavar="STEP",
        help="faults.router_restarts: SIGKILL the router at STEP and start a new one; repeatable",
    )  # fmt: skip
    swarm.add_argument(
        "--agents-per-process", type=at_least(1), default=1, metavar="K",
        help="run K spacecraft in each agent process, each still its own agent (default 1: "
        "every spacecraft its own process; docs/SCALING.md)",
    )  # fmt: skip
    swarm.add_argument(
        "--hosts", type=at_least(1), default=1, metavar="H",
        help="H Zenoh routers in a mesh on loopback, one per simulated host, the agents spread "
        "over them (a shell's planes in turn); default 1",
    )  # fmt: skip
    swarm.add_argument(
        "--secure", action="store_true",
        help="per-run Zenoh users and an access-control list: each node may send and receive "
        "only its own keys",
    )  # fmt: skip
    swarm.set_defaults(func=cmd_swarm)
    add_sweep_parser(sub)
    add_links_parser(sub)
    add_report_parser(sub)
    add_node_parsers(sub)
    add_credentials_parser(sub)
    view = sub.add_parser("view", help="open a run's Rerun recording")
    view.add_argument("dir", type=Path, metavar="DIR", help="a run folder (or a .rrd file)")
    view.add_argument("--web", action="store_true", help="serve the web viewer on loopback")
    view.set_defaults(func=cmd_view)
    return parser


def main(argv: list[str] | None = None, started_s: float | None = None) -> int:
    """``started_s``: perf_counter when the command started (orchestrator/cli/entry.py), for
    the swarm's start-up from the command; None: not known."""
    parser = build_parser()
    args = parser.parse_args(argv)
    args.started_s = started_s
    try:
        return args.func(args)
    except ScenarioError as exc:
        print(f"ringmpc {args.command}: error: {exc}", file=sys.stderr)
        return Exit.USAGE
    except KeyboardInterrupt:
        print(f"ringmpc {args.command}: interrupted", file=sys.stderr)
        return Exit.INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
