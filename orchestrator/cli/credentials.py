"""`ringmpc credentials`: the users and the router configuration of a secured deployment.

For swarms the orchestrator does not spawn (containers, several hosts), this writes what
`ringmpc swarm --secure` makes for itself: one Zenoh user per node with a random password,
the router's user dictionary, a zenohd configuration (JSON5) with usrpwd authentication and
the run's access-control list, and one environment file per node. Everything goes into one
new private directory (0700, files 0600); nothing is ever printed.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from ringmpc.agents.registry import controller_spec
from ringmpc.messages.names import Role
from ringmpc.messages.security import DICTIONARY_FILE, RunCredentials, acl_config
from ringmpc.orchestrator.cli.argtypes import endpoint

ROUTER_CONFIG = "router.json5"


def add_credentials_parser(sub) -> None:
    p = sub.add_parser("credentials", help="users and router config for a secured deployment")
    p.add_argument("--scenario", type=Path, required=True, metavar="FILE.toml")
    p.add_argument("--run", required=True, help="the run id every node will be given")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="a new directory")
    p.add_argument(
        "--listen", type=endpoint, default="tcp/0.0.0.0:7447", help="the router's endpoint"
    )
    p.add_argument(
        "--dictionary-path", metavar="PATH",
        help="where the router will find the user dictionary (default: DIR's, absolute)",
    )  # fmt: skip
    p.set_defaults(func=cmd_credentials)


def private_write(path: Path, text: str) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o600)
    with os.fdopen(fd, "w") as fh:
        fh.write(text)


def write_deployment(scenario, run: str, out: Path, listen: str, dictionary_path=None) -> list:
    """Write the users, the router config and one .env per node into ``out`` (must not
    exist); returns the users."""
    brain = Role.CENTRAL if controller_spec(scenario.controller.kind).central else Role.AGENT
    roles = (Role.PLANT, brain, Role.VIEWER, Role.ORCHESTRATOR, Role.OPERATOR)
    sats = scenario.survivor_ids()
    creds = RunCredentials(sats, roles)
    out.mkdir(mode=0o700, parents=True)
    dictionary = creds.write_dictionary(out)
    config = {
        "mode": "router",
        "listen": {"endpoints": [listen]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "auth": {"usrpwd": {"dictionary_file": dictionary_path or str(dictionary.resolve())}}
        },
        "access_control": acl_config(run, sats, roles),
    }
    private_write(out / ROUTER_CONFIG, json.dumps(config, indent=2) + "\n")
    for user in creds.users:
        env = creds.env_for(user)
        private_write(out / f"{user}.env", "".join(f"{k}={v}\n" for k, v in env.items()))
    return list(creds.users)


def cmd_credentials(args) -> int:
    from ringmpc.orchestrator.cli.nodes import scenario_and_run
    from ringmpc.orchestrator.scenario import ScenarioError

    scenario, run = scenario_and_run(args)
    if args.out.exists():
        raise ScenarioError(f"--out: {args.out} exists; give a new directory (nothing written)")
    users = write_deployment(scenario, run, args.out, args.listen, args.dictionary_path)
    print(
        f"wrote {args.out}/{ROUTER_CONFIG} (zenohd -c), {DICTIONARY_FILE} and {len(users)} "
        f"environment files ({users[0]}.env ... {users[-1]}.env); keep them private"
    )
    return 0
