"""`ringmpc` command line. Bad input: one line on stderr naming the option, exit status 2."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ringmpc.messages.names import Exit, ViewerMode
from ringmpc.messages.node_args import run_id
from ringmpc.orchestrator.cli.argtypes import at_least, endpoint, seconds
from ringmpc.orchestrator.cli.credentials import add_credentials_parser
from ringmpc.orchestrator.cli.inject import add_inject_parser
from ringmpc.orchestrator.cli.nodes import add_node_parsers
from ringmpc.orchestrator.cli.parsing import OneLineParser
from ringmpc.orchestrator.cli.sweep import add_links_parser, add_report_parser, add_sweep_parser
from ringmpc.orchestrator.scenario import Scenario, ScenarioError
from ringmpc.orchestrator.scenario.flags import add_scenario_flags, scenario_from_args
from ringmpc.orchestrator.sim.results import WriteError


def add_scenario_options(p: argparse.ArgumentParser, command: str) -> None:
    """The options shared by `run` and `swarm`: the scenario's flags (made from its schema,
    orchestrator/scenario/flags.py; defaults: the paper's Table 1), --out and --dry-run."""
    add_scenario_flags(p, command)
    p.add_argument("--out", type=Path, metavar="DIR", help="run folder, default runs/<controller>")
    p.add_argument(
        "--dry-run", action="store_true",
        help="check every input (scenario, --out, --connect) and exit; start and write nothing",
    )  # fmt: skip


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
    from ringmpc import api
    from ringmpc.orchestrator.cli.progress import step_progress
    from ringmpc.orchestrator.sim.results import human_summary

    scenario = scenario_from_args(args)
    out_dir = args.out or default_out(scenario, "run")
    if args.dry_run:
        api.preflight_run(out_dir)
        return dry_run("run", scenario, out_dir)
    from ringmpc.orchestrator.viewer.observer import keep_serving

    with step_progress(scenario.run.steps, "run") as tick:
        result = api.run(scenario, out=out_dir, viewer=args.viewer, progress=tick, keep_viewer=True)
    print(human_summary(result.metrics))
    recorded = f", {result.recording.name}" if result.recording else ""
    print(f"  wrote            {out_dir}/result.json, traces.csv{recorded}")
    if result.served is not None:  # --viewer serve: up until Ctrl-C (in a terminal)
        keep_serving(result.served)
        result.served.stop()
    return 0


def cmd_controllers(args) -> int:
    """The installed controllers: the built-ins and every plugin's, with their options."""
    from ringmpc.agents.registry import broken, controllers
    from ringmpc.messages.options import section_fields

    found = controllers()
    width = max(map(len, [*found, *broken()]))
    for name, spec in found.items():
        where = "built-in" if spec.builtin else "plugin"
        central = ", central" if spec.central else ""
        print(f"{name:<{width}} {where}, exchanges {spec.exchange}{central}: {spec.summary}")
        for d in section_fields(name, spec.options) if spec.options else ():
            flag = f" ({d.option.flag})" if d.option.flag else ""
            unit = f" {d.option.unit}" if d.option.unit else ""
            print(f"    [{name}] {d.name} = {d.default!r}{unit}{flag}: {d.option.help}")
    for name, why in broken().items():
        print(f"{name:<{width}} BROKEN: {why}")
    return Exit.OK


def cmd_presets(args) -> int:
    """The named presets: what each sets, and the study that chose it."""
    from ringmpc.orchestrator.scenario.presets import PRESETS, as_toml

    for name, preset in PRESETS.items():
        print(f"{name}: {preset.summary} ({preset.study})")
        for dotted, value in preset.fields.items():
            print(f"    {dotted} = {as_toml(value)}")
    return Exit.OK


def cmd_export(args) -> int:
    from ringmpc.orchestrator.experiments.export import export_run

    formats = tuple(f.strip() for f in args.format.split(",") if f.strip())
    written = export_run(args.dir, args.out, formats)
    oem = [p for p in written if p.suffix == ".oem"]
    if oem:
        print(f"  wrote {len(oem)} OEM files, {oem[0].parent}/sat-*.oem")
    for path in written:
        if path.suffix != ".oem":
            print(f"  wrote {path}")
    return Exit.OK


def cmd_check_controller(args) -> int:
    """The conformance kit on an installed controller (orchestrator/experiments/conformance.py)."""
    from ringmpc.agents.registry import RegistryError
    from ringmpc.orchestrator.experiments.conformance import check_controller, passed, report

    try:
        checks = check_controller(args.name, swarm=not args.no_swarm, budget_ms=args.budget_ms)
    except RegistryError as exc:
        raise ScenarioError(f"NAME: {exc}") from None
    print(report(checks))
    return Exit.OK if passed(checks) else Exit.FAILED


def cmd_schema(args) -> int:
    """The scenario's JSON Schema (editors check scenario files with it) or reference page."""
    installed = not args.builtin
    if args.result:  # result.json's, not the scenario's
        from ringmpc.orchestrator.sim import result_schema

        out = result_schema.reference_markdown() if args.markdown else result_schema.schema_text()
        print(out, end="")
    elif args.markdown:
        from ringmpc.orchestrator.scenario.reference import reference_markdown

        print(reference_markdown(installed), end="")
    else:
        from ringmpc.orchestrator.scenario.json_schema import schema_text

        print(schema_text(installed), end="")
    return Exit.OK


def cmd_docs(args) -> int:
    """Build the site (warnings are errors), or print the CLI reference."""
    if args.cli_reference:
        from ringmpc.orchestrator.cli.reference import cli_reference

        print(cli_reference(build_parser()), end="")
        return Exit.OK
    from ringmpc.orchestrator.cli.docs import DocsError, build_site, find_config

    try:
        built = build_site(find_config(), args.out)
    except DocsError as exc:
        print(f"ringmpc docs: error: {exc}", file=sys.stderr)
        return Exit.FAILED
    print(f"ringmpc docs: {built['pages']} pages, {built['bytes'] / 1e6:.1f} MB in "
          f"{built['site']}; open {built['site'] / 'index.html'}")  # fmt: skip
    return Exit.OK


def cmd_view(args) -> int:
    """Open a saved recording: the native viewer, or with --web the web viewer on loopback."""
    import os
    import subprocess

    from ringmpc.orchestrator.viewer.observer import RECORDING, rerun_cli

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
    from ringmpc import api
    from ringmpc.orchestrator.cli.progress import step_progress
    from ringmpc.orchestrator.swarm.supervisor import SwarmError, SwarmInterrupted

    scenario = scenario_from_args(args)
    out_dir = args.out or default_out(scenario, "swarm")
    settings = {
        "viewer": args.viewer, "deadline_s": args.deadline_s,
        "hosts": args.netns_hosts or args.hosts, "netns": bool(args.netns_hosts),
        "agents_per_process": args.agents_per_process, "connect": args.connect,
        "secure": args.secure,
    }  # fmt: skip
    if args.dry_run:
        options = api.swarm_options(**settings)
        api.preflight_swarm(scenario, out_dir, options, args.connect_timeout_s)
        return dry_run("swarm", scenario, out_dir)
    try:
        with step_progress(scenario.run.steps, "swarm") as tick:
            flown = api.swarm(
                scenario, out=out_dir, connect_timeout_s=args.connect_timeout_s, run_id=args.run,
                progress=tick, started_s=args.started_s, **settings,
            )  # fmt: skip
    except SwarmInterrupted as exc:
        print(f"ringmpc swarm: {exc} before the first step; nothing to write", file=sys.stderr)
        return Exit.TERMINATED if str(exc) == "SIGTERM" else Exit.INTERRUPTED
    except SwarmError as exc:
        print(f"ringmpc swarm: error: {exc}", file=sys.stderr)
        return Exit.FAILED
    result = flown.metrics
    from ringmpc.orchestrator.sim.results import human_summary  # loaded with the swarm's supervisor

    msg = result["messaging"]
    print(human_summary(result))
    print(
        f"  swarm            {msg['processes']} processes, {msg['messages_per_step']:.0f} messages"
        f"/step, step wall median {_ms_or_unknown(msg['step_wall_ms']['median'])}, "
        f"{_or_unknown(msg['deadline_misses'])} deadline misses, status {msg['status']}"
    )
    recorded = ", recording.rrd" if args.viewer != ViewerMode.NONE else ""
    print(f"  wrote            {out_dir}/result.json, traces.csv{recorded}, logs/")
    if not result.get("complete", False):
        by = result.get("interrupted_by")
        return (
            Exit.FAILED if by is None else Exit.TERMINATED if by == "SIGTERM" else Exit.INTERRUPTED
        )
    return 0


def _ms_or_unknown(value) -> str:
    return "unknown" if value is None else f"{value:.1f} ms"


def _or_unknown(value) -> str:
    """A count a partial run does not have (null in result.json) reads "unknown"."""
    return "unknown" if value is None else str(value)


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="ringmpc", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser)
    # run's and swarm's usage is given: argparse's own, a hundred flags long, fails to format
    # on Python 3.11 with the flags' mutually exclusive groups (their --help crashed)
    run = sub.add_parser(
        "run", help="simulate a scenario in this process", usage="ringmpc run [options]"
    )
    add_scenario_options(run, "run")
    run.add_argument(
        "--viewer", choices=list(ViewerMode), default=ViewerMode.NONE, help="default: none"
    )
    run.set_defaults(func=cmd_run)
    swarm = sub.add_parser(
        "swarm",
        help="every spacecraft its own process, over Zenoh",
        usage="ringmpc swarm [options]",
    )
    add_scenario_options(swarm, "swarm")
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
        "--agents-per-process", type=at_least(1), default=1, metavar="K",
        help="run K spacecraft in each agent process, each still its own agent (default 1: "
        "every spacecraft its own process; docs/SCALING.md)",
    )  # fmt: skip
    swarm.add_argument(
        "--hosts", type=at_least(1), default=1, metavar="H",
        help="H Zenoh routers on loopback, one per simulated host, each joined to the first, the "
        "agents spread over them (a shell's planes in turn); default 1",
    )  # fmt: skip
    swarm.add_argument(
        "--netns-hosts", type=at_least(1), metavar="H",
        help="H hosts as Linux network namespaces on a bridge made for the run (root), a "
        "router in each on its own address, every node in its host's (docs/DEPLOY.md); "
        "instead of --hosts",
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
    add_inject_parser(sub)
    schema = sub.add_parser("schema", help="print the scenario file's JSON Schema (or reference)")
    schema.add_argument(
        "--markdown", action="store_true",
        help="print the reference page (docs/SCENARIO.md, docs/RESULTS.md with --result) "
        "instead of the JSON Schema",
    )  # fmt: skip
    schema.add_argument(
        "--result", action="store_true",
        help="result.json's schema (docs/result.schema.json) instead of the scenario file's",
    )  # fmt: skip
    schema.add_argument(
        "--builtin", action="store_true",
        help="the built-in sections only, as shipped (default: with the installed plugins')",
    )  # fmt: skip
    schema.set_defaults(func=cmd_schema)
    listed = sub.add_parser("controllers", help="list the installed controllers")
    listed.set_defaults(func=cmd_controllers)
    presets = sub.add_parser("presets", help="list the named presets (--preset NAME)")
    presets.set_defaults(func=cmd_presets)
    check = sub.add_parser("check-controller", help="fly a controller through the conformance kit")
    check.add_argument("name", metavar="NAME", help="an installed controller (ringmpc controllers)")
    check.add_argument("--no-swarm", action="store_true", help="skip the swarm == run check")
    check.add_argument(
        "--budget-ms", type=seconds(1e6), default=100.0, metavar="MS",
        help="the decision time's budget (its p95), default 100 ms",
    )  # fmt: skip
    check.set_defaults(func=cmd_check_controller)
    export = sub.add_parser("export", help="a run's trajectories as CCSDS OEM and CZML")
    export.description = (
        "Write a finished run's trajectories: one CCSDS OEM (KVN) file per satellite and a "
        "CZML file for Cesium (orchestrator/experiments/export.py says the frame and epoch)."
    )
    export.add_argument("dir", type=Path, metavar="DIR", help="a run folder (of run or swarm)")
    export.add_argument("--out", type=Path, metavar="DIR", help="default DIR/export")
    export.add_argument(
        "--format", default="oem,czml", metavar="F,F",
        help="what to write: oem, czml or both (default oem,czml)",
    )  # fmt: skip
    export.set_defaults(func=cmd_export)
    docs = sub.add_parser("docs", help="build the documentation site (docs/) into site/")
    docs.add_argument("--out", type=Path, metavar="DIR", help="default: site/ beside mkdocs.yml")
    docs.add_argument(
        "--cli-reference", action="store_true",
        help="print the command line's reference page (docs/CLI.md) instead",
    )  # fmt: skip
    docs.set_defaults(func=cmd_docs)
    view = sub.add_parser("view", help="open a run's Rerun recording")
    view.add_argument("dir", type=Path, metavar="DIR", help="a run folder (or a .rrd file)")
    view.add_argument("--web", action="store_true", help="serve the web viewer on loopback")
    view.set_defaults(func=cmd_view)
    return parser


def refused(argv: list[str]) -> int | None:
    """`ringmpc swarm`'s inputs checked as --dry-run checks them, before the command starts
    anything: the exit status and the one line on stderr when one is bad, else None."""
    from ringmpc import api
    from ringmpc.agents.registry import RegistryError

    try:
        args = build_parser().parse_args(argv)  # a usage error exits 2 here, with its line
        scenario = scenario_from_args(args)
        options = api.swarm_options(
            args.viewer, args.deadline_s, args.agents_per_process,
            args.netns_hosts or args.hosts, args.connect, args.secure, bool(args.netns_hosts),
        )  # fmt: skip
        api.preflight_swarm(scenario, args.out or default_out(scenario, "swarm"), options,
                            args.connect_timeout_s)  # fmt: skip
    except (ScenarioError, RegistryError) as exc:
        print(f"ringmpc swarm: error: {exc}", file=sys.stderr)
        return Exit.USAGE
    return None


def main(argv: list[str] | None = None, started_s: float | None = None) -> int:
    """``started_s``: perf_counter when the command started (orchestrator/cli/entry.py), for
    the swarm's start-up from the command; None: not known."""
    from ringmpc.agents.registry import RegistryError

    try:
        parser = build_parser()  # the installed plugins' flags among them
    except RegistryError as exc:  # a broken plugin: named, not a traceback
        print(f"ringmpc: error: {exc}", file=sys.stderr)
        return Exit.USAGE
    args = parser.parse_args(argv)
    args.started_s = started_s
    try:
        return args.func(args)
    except ScenarioError as exc:
        print(f"ringmpc {args.command}: error: {exc}", file=sys.stderr)
        return Exit.USAGE
    except WriteError as exc:  # the machine's: a full disk, a quota
        print(f"ringmpc {args.command}: error: {exc}", file=sys.stderr)
        return Exit.FAILED
    except OSError as exc:  # one line naming the path, never a traceback
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"ringmpc {args.command}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return Exit.FAILED
    except KeyboardInterrupt:
        print(f"ringmpc {args.command}: interrupted", file=sys.stderr)
        return Exit.INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
