"""`ringmpc inject`: a fault for a running swarm, from a step on or now.

It asks the swarm's plant over the run's router (a Zenoh query on keys.inject): the plant,
which owns the clock, checks the fault against the run as it stands and applies it from a step
boundary (plant/injections.py), or refuses it; either way one line says which, and the swarm
runs on. A run folder's ``live.json`` (orchestrator/swarm/live.py) names the run, its router
and, under ``--secure``, the operator's credentials; or give the run id and ``--connect``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from ringmpc.messages.names import Exit, InjectAction, MessageKind
from ringmpc.messages.node_args import endpoint
from ringmpc.messages.schemas import NOW, Injection, InjectReply
from ringmpc.orchestrator.cli.argtypes import at_least, seconds
from ringmpc.orchestrator.scenario.flag_types import integer, number

ASK_AGAIN_S = 0.1  # no plant answered: ask again this much later
USAGE = {
    InjectAction.CUT: "SENDER RECEIVER",
    InjectAction.RESTORE: "SENDER RECEIVER",
    InjectAction.PARTITION: "ID [ID ...]",
    InjectAction.HEAL: "",
    InjectAction.DROP: "P",
    InjectAction.DROP_STOP: "",
    InjectAction.CRASH: "SAT",
    InjectAction.RESTART: "SAT",
    InjectAction.DEORBIT: "SAT",
}


def add_inject_parser(sub) -> None:
    p = sub.add_parser(MessageKind.INJECT, help="inject a fault into a running swarm (live)")
    p.description = __doc__.split("\n\n")[0]
    p.add_argument("run", metavar="RUN", help="a running swarm's folder (its live.json), or its "
                   "run id with --connect")  # fmt: skip
    p.add_argument("action", choices=list(InjectAction), metavar="ACTION",
                   help="; ".join(f"{a} {u}".strip() for a, u in USAGE.items()))  # fmt: skip
    p.add_argument("values", nargs="*", metavar="VALUE", help="satellite ids, or drop's P")
    p.add_argument("--at", type=at_least(0), metavar="STEP", help="from this step (default: "
                   "now, the next step boundary)")  # fmt: skip
    p.add_argument("--burst", type=number, default=0.0, metavar="STEPS", help="drop: in "
                   "gilbert-elliott bursts this many steps long on average (default 0: "
                   "independent drops)")  # fmt: skip
    p.add_argument("--burst-loss", type=number, default=1.0, metavar="L",
                   help="drop --burst: the loss probability while bad (default 1)")  # fmt: skip
    p.add_argument("--connect", type=endpoint, metavar="tcp/HOST:PORT",
                   help="the run's router (default: its live.json's)")  # fmt: skip
    p.add_argument("--credentials", type=Path, metavar="FILE.env",
                   help="the operator's user (ringmpc credentials' operator.env; default: the "
                   "--secure run's own, from its live.json)")  # fmt: skip
    p.add_argument("--timeout-s", type=seconds(600.0), default=5.0, metavar="S",
                   help="how long the router and the plant may take (default 5)")  # fmt: skip
    p.set_defaults(func=cmd_inject)


def build_args(*argv: str) -> argparse.Namespace:
    """`ringmpc inject ARGV ...` parsed (for scripts and tests that ask from Python)."""
    parser = argparse.ArgumentParser(prog="ringmpc")
    add_inject_parser(parser.add_subparsers())
    return parser.parse_args([MessageKind.INJECT, *argv])


class InjectError(RuntimeError):
    """A one-line reason `ringmpc inject` could not ask (exit 1)."""


def wanted(args) -> Injection:
    """The injection the arguments ask for (its shape only: the plant checks the rest)."""
    action = InjectAction(args.action)
    usage = f"{action} {USAGE[action]}".strip()
    try:
        if action == InjectAction.DROP:
            (drop,) = (number(v) for v in args.values)
            return Injection(_step(args), action, (), drop, args.burst, args.burst_loss)
        sats = tuple(integer(v) for v in args.values)
    except (ValueError, argparse.ArgumentTypeError):
        raise InjectError(f"expected {usage}, got {' '.join(args.values) or 'nothing'}") from None
    counts = {"": 0, "SAT": 1, "SENDER RECEIVER": 2}
    count = counts.get(USAGE[action])
    if (count is not None and len(sats) != count) or (count is None and not sats):
        raise InjectError(f"expected {usage}, got {' '.join(args.values) or 'nothing'}")
    return Injection(_step(args), action, sats)


def _step(args) -> int:
    return NOW if args.at is None else args.at


def target(args) -> tuple[str, str, Path | None]:
    """(run id, router endpoint, the operator's credentials file or None)."""
    folder = Path(args.run)
    if folder.is_dir():
        card_path = folder / "live.json"
        try:
            card = json.loads(card_path.read_text())
        except FileNotFoundError:
            raise InjectError(f"{folder}: no live.json, no swarm runs there (it ended, or "
                              "never started)") from None  # fmt: skip
        except (OSError, ValueError) as exc:
            raise InjectError(f"{card_path}: unreadable ({exc})") from None
        operator = card.get("operator_env")
        creds = args.credentials or (Path(operator) if operator else None)
        return card["run_id"], args.connect or card["endpoint"], creds
    from ringmpc.messages.keys import check_run

    try:
        check_run(args.run)
    except ValueError as exc:
        raise InjectError(f"RUN: not a folder, and {exc}") from None
    if args.connect is None:
        raise InjectError("RUN is a run id: give its router with --connect")
    return args.run, args.connect, args.credentials


def credentials(path: Path | None) -> dict:
    """The client config entries of an operator's .env file (USER=..., PASSWORD=...)."""
    if path is None:
        return {}
    from ringmpc.messages.transport import ENV_PASSWORD, ENV_USER

    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise InjectError(f"--credentials: {path}: {exc.strerror or exc}") from None
    env = dict(line.split("=", 1) for line in lines if "=" in line)
    if ENV_USER not in env or ENV_PASSWORD not in env:
        raise InjectError(f"--credentials: {path} names no user ({ENV_USER}, {ENV_PASSWORD})")
    return {
        "transport/auth/usrpwd/user": env[ENV_USER],
        "transport/auth/usrpwd/password": env[ENV_PASSWORD],
    }


def ask(run_id: str, connect: str, auth: dict, injection: Injection, timeout_s: float):
    """The plant's reply, or InjectError."""
    import zenoh

    from ringmpc.messages import codec, keys
    from ringmpc.messages.transport import client_config

    config = client_config(connect, auth | {"connect/timeout_ms": int(timeout_s * 1000)})
    try:
        session = zenoh.open(config)
    except zenoh.ZError:
        who = f" as {auth['transport/auth/usrpwd/user']!r}" if auth else ""
        raise InjectError(f"the router at {connect} did not admit us{who} within {timeout_s:g} "
                          "s: no router there, or wrong credentials") from None  # fmt: skip
    # A query nobody answers returns at once: the plant may not have declared its queryable
    # yet (a run just started), so it is asked again until the time is up.
    until = time.monotonic() + timeout_s
    try:
        payload = codec.encode(injection)
        while (left := until - time.monotonic()) > 0:
            for reply in session.get(keys.inject(run_id), payload=payload, timeout=left):
                if reply.ok is not None:
                    return codec.decode(reply.ok.payload.to_bytes(), InjectReply)
            time.sleep(min(ASK_AGAIN_S, max(until - time.monotonic(), 0.0)))
    finally:
        session.close()
    raise InjectError(f"no answer from run {run_id}'s plant within {timeout_s:g} s: the run "
                      "is over, or these credentials are not its operator's")  # fmt: skip


def cmd_inject(args) -> int:
    try:
        injection = wanted(args)
        run_id, connect, creds = target(args)
        reply = ask(run_id, connect, credentials(creds), injection, args.timeout_s)
    except InjectError as exc:
        print(f"ringmpc inject: error: {exc}", file=sys.stderr)
        return Exit.FAILED
    if not reply.accepted:
        print(f"ringmpc inject: {reply.text}", file=sys.stderr)
        return Exit.FAILED
    print(f"ringmpc inject: {reply.text}")
    return Exit.OK
