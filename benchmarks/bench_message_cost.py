"""What one message costs a node: CPU per message received and answered, alone and in a crowd.

Pairs of client processes on one router (loopback, the swarm's configs) play ping-pong with a
dmpc-coop round message: each decodes what arrives, encodes an answer and puts it, N times.
Every process reports its CPU and wall per message. Three ways of handing a sample to the
work are compared:

- ``queue``: the nodes' way (messages/transport.py): the Zenoh callback pushes the bytes into
  a queue that the main thread reads;
- ``callback``: the work done in the callback itself, on Zenoh's receive thread;
- ``channel``: Zenoh's own FIFO channel, read by the main thread (no Python in Zenoh's threads).

``--pairs 1,16``: one pair alone, then 16 pairs at once (32 processes on the machine's cores,
as a swarm's 35 agents are). ``--endpoint unix`` uses a Unix socket instead of TCP.

    python benchmarks/bench_message_cost.py --pairs 1,16 --modes queue,callback,channel
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import resource
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
import zenoh  # noqa: E402
from _common import emit  # noqa: E402

from ringmpc.messages import codec  # noqa: E402
from ringmpc.messages.schemas import CoopRound  # noqa: E402
from ringmpc.messages.transport import client_config, free_loopback_port  # noqa: E402

MODES = ("queue", "callback", "channel")
SETTLE_S = 2.0  # after both players' tokens are seen: the routes are in place


def round_message(step: int, rnd: int, sender: int) -> CoopRound:
    return CoopRound(
        step=step, sender=sender, round=rnd, terminal_rad=0.1, copy_ids=(1, 2),
        copies_rad=np.array([0.1, 0.2]), edge_z_rad=np.array([0.1, 0.2]),
        edge_dual=np.array([0.0, 0.1]), settled=False, final=False,
    )  # fmt: skip


def cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def play(endpoint: str, pair: int, me: int, n: int, mode: str) -> dict:
    """One player: n messages received and (but the last) answered; its cost per message."""
    prefix = f"bench/cost/{pair}"
    with zenoh.open(client_config(endpoint)) as session:
        pub = session.declare_publisher(
            f"{prefix}/to/{1 - me}", congestion_control=zenoh.CongestionControl.BLOCK
        )
        count, done = [0], threading.Event()

        def work(payload: bytes) -> None:
            msg = codec.decode(payload, CoopRound)
            count[0] += 1
            if count[0] >= n:
                done.set()
            if count[0] <= n:
                pub.put(codec.encode(round_message(msg.step, msg.round + 1, me)))

        inbox: queue.SimpleQueue = queue.SimpleQueue()
        key = f"{prefix}/to/{me}"
        if mode == "queue":
            handler = zenoh.handlers.Callback(
                lambda s: inbox.put((str(s.key_expr), s.payload.to_bytes())), indirect=False
            )
        elif mode == "callback":
            handler = zenoh.handlers.Callback(
                lambda s: (str(s.key_expr), work(s.payload.to_bytes())), indirect=False
            )
        else:
            handler = zenoh.handlers.FifoChannel(1024)
        sub = session.declare_subscriber(key, handler)
        token = session.liveliness().declare_token(f"{prefix}/alive/{me}")
        until = time.monotonic() + 60
        while len(list(session.liveliness().get(f"{prefix}/alive/*"))) < 2:
            if time.monotonic() > until:
                raise SystemExit(f"pair {pair}: no partner")
            time.sleep(0.05)
        time.sleep(SETTLE_S)
        c0, t0 = cpu_s(), time.perf_counter()
        if me == 0:
            pub.put(codec.encode(round_message(0, 1, me)))
        deadline = time.monotonic() + 300
        while count[0] < n and time.monotonic() < deadline:
            if mode == "queue":
                try:
                    work(inbox.get(timeout=0.1)[1])
                except queue.Empty:
                    pass
            elif mode == "callback":
                done.wait(0.1)
            else:
                sample = sub.try_recv()
                if sample is None:
                    sample = sub.recv()
                str(sample.key_expr)
                work(sample.payload.to_bytes())
        wall, used = time.perf_counter() - t0, cpu_s() - c0
        time.sleep(0.5)  # the partner's last message may still be on its way
        token.undeclare()
        sub.undeclare()
        pub.undeclare()
    return {"received": count[0], "cpu_us": used / n * 1e6, "wall_us": wall / n * 1e6}


def run_mode(endpoint: str, pairs: int, n: int, mode: str, out: Path) -> dict:
    """Every pair at once; the medians over the players."""
    players = []
    for pair in range(pairs):
        for me in (0, 1):
            args = [sys.executable, __file__, "--play", endpoint, str(pair), str(me), str(n), mode]
            log = (out / f"{mode}-{pairs}-{pair}-{me}.json").open("w")
            players.append((subprocess.Popen(args, stdout=log, cwd=ROOT), log))
    reports = []
    try:
        for proc, log in players:
            proc.wait(600)
            log.close()
            with open(log.name) as fh:
                reports.append(json.loads(fh.read().strip().splitlines()[-1]))
    finally:
        for proc, _ in players:
            if proc.poll() is None:
                proc.kill()
                proc.wait(10)
    return {
        "players": len(reports),
        "all_received": all(r["received"] >= n for r in reports),
        "cpu_us_per_message": statistics.median(r["cpu_us"] for r in reports),
        "wall_us_per_message": statistics.median(r["wall_us"] for r in reports),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, default=2000, help="messages each player receives")
    ap.add_argument("--pairs", default="1,16", help="pair counts, each run on its own")
    ap.add_argument("--modes", default=",".join(MODES))
    ap.add_argument("--endpoint", choices=("tcp", "unix"), default="tcp")
    args = ap.parse_args()
    modes = args.modes.split(",")
    if not set(modes) <= set(MODES):
        raise SystemExit(f"--modes: each must be one of {', '.join(MODES)}, got {args.modes!r}")
    pair_counts = [int(p) for p in args.pairs.split(",")]
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        if args.endpoint == "unix":
            endpoint = f"unixsock-stream/{out / 'router.sock'}"
        else:
            endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
        router = subprocess.Popen(
            [sys.executable, "-m", "ringmpc.orchestrator.swarm.router_node", "--listen", endpoint],
            cwd=ROOT, stderr=(out / "router.log").open("w"),
        )  # fmt: skip
        try:
            time.sleep(1.0)
            for pairs in pair_counts:
                for mode in modes:
                    print(f"{pairs} pair(s), {mode}", file=sys.stderr, flush=True)
                    row = run_mode(endpoint, pairs, args.n, mode, out)
                    results.append({"pairs": pairs, "mode": mode, **row})
        finally:
            router.kill()
            router.wait(10)
    emit({
        "benchmark": "message_cost",
        "messages_per_player": args.n,
        "endpoint": args.endpoint,
        "zenoh_runtime": os.environ.get("ZENOH_RUNTIME", "default"),
        "results": results,
    })  # fmt: skip


if __name__ == "__main__":
    if len(sys.argv) == 7 and sys.argv[1] == "--play":
        endpoint, pair, me, n, mode = sys.argv[2:]
        print(json.dumps(play(endpoint, int(pair), int(me), int(n), mode)), flush=True)
    else:
        main()
