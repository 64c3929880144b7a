"""Router node: one Zenoh router as its own process, until SIGTERM.

The swarm runs its router in a child process so a router restart is a real one (SIGKILL,
then a new process on the same port: Zenoh rebinds at once, clients reconnect by
themselves). With ``--peer`` it joins other routers: a mesh, one router per host, each
host's nodes its clients (docs/DEPLOY.md). With ``--secure-dir`` it authenticates every
client against the run's user dictionary in that directory and applies the run's
access-control list (messages/security.py); no password is ever on its command line.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time

import zenoh

from ringmpc.messages import keys
from ringmpc.messages.node_args import endpoint, id_list
from ringmpc.messages.run_node import node_session
from ringmpc.messages.security import ROLES, acl_config, router_auth
from ringmpc.messages.transport import router_config


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        prog="python -m ringmpc.orchestrator.swarm.router_node", description=__doc__
    )
    ap.add_argument("--listen", type=endpoint, required=True, help="e.g. tcp/127.0.0.1:7447")
    ap.add_argument(
        "--peer", type=endpoint, action="append", default=[], metavar="tcp/HOST:PORT",
        help="another router to connect to (a mesh of routers, one per host); repeatable",
    )  # fmt: skip
    ap.add_argument(
        "--dead-link-s", type=float, metavar="S",
        help="a mesh: a link to a router that stopped answering is closed after S seconds "
        "(its lease; and a blocked send waits at most that long), not Zenoh's 10 s",
    )  # fmt: skip
    ap.add_argument("--secure-dir", help="directory holding the run's user dictionary")
    ap.add_argument("--run", help="run id (secure: the key space the ACL covers)")
    ap.add_argument("--sats", type=id_list, default=[], help="secure: the agents' satellites")
    ap.add_argument("--roles", default=",".join(ROLES), help="secure: the node roles of the run")
    return ap.parse_args(argv)


def config_from(args) -> zenoh.Config:
    if args.secure_dir is None:
        mesh = {"connect/endpoints": args.peer, "connect/retry": MESH_RETRY} if args.peer else {}
        if args.dead_link_s:
            mesh |= dead_link(args.dead_link_s)
        return router_config(args.listen, mesh or None)
    run = keys.check_run(args.run)
    roles = tuple(r for r in args.roles.split(",") if r)
    extra = router_auth(args.secure_dir) | {"access_control": acl_config(run, args.sats, roles)}
    return router_config(args.listen, extra)


# A restarted router rejoins the mesh as fast as a client rejoins its router (Zenoh's router
# default is 1 s, then up to 4 s): its clients' agents, back within 0.2 s, see the plant's
# token again before their 0.5 s grace ends (messages/liveness.py), not after it; with the
# default, under load, a restarted host's agents took the plant for gone and ended.
MESH_RETRY = {"period_init_ms": 50, "period_max_ms": 200, "period_increase_factor": 2}


def dead_link(seconds: float) -> dict:
    """Close a link to a peer that stopped answering after ``seconds``: its lease, and the
    longest a blocked send (the lockstep's congestion control) waits on its full queue.
    Zenoh's defaults (10 s, 5 s) let one host cut off stall the whole mesh for about 11 s
    (docs/DEPLOY.md, "Hosts as network namespaces")."""
    return {
        "transport/link/tx/queue/congestion_control/block/wait_before_close": int(seconds * 1e6),
    }


PARENT_GONE_GRACE_S = 2.0  # the orchestrator died: the nodes' last words still get through


def main(argv=None) -> int:
    args = parse_args(argv)
    zenoh.init_log_from_env_or("error")  # its errors in its log; RUST_LOG=zenoh=debug for more
    with node_session(lambda: config_from(args)) as (_, stop):
        print(f"router: listening on {args.listen}", file=sys.stderr, flush=True)
        while not stop.stopped:
            time.sleep(0.1)
        if stop.parent_gone:
            print("router: the orchestrator is gone; stopping", file=sys.stderr, flush=True)
            time.sleep(PARENT_GONE_GRACE_S)
    if stop.parent_gone and args.secure_dir:
        # nobody else is left to delete the run's passwords
        shutil.rmtree(args.secure_dir, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
