"""What one DMPC-IS step's plan traffic costs Zenoh at N agents (docs/SCALING.md): prints JSON.

A router on loopback; N subscriptions on the plan keys (ringmpc's own key scheme, one per
agent), held in one session (all agents of a host in one session) or in one session each;
one publishing session puts N 3 kB plans, each to two neighbors, by plain ``session.put`` or
through declared publishers. Reported per layout: the wall time until all 2N deliveries
arrived and the router's CPU seconds, the best of ``--repeats``.

    python benchmarks/bench_routing.py --agents 200,750,1500
"""

from __future__ import annotations

import argparse
import os
import queue
import subprocess
import sys
import time
from pathlib import Path

import zenoh

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import emit  # noqa: E402

from ringmpc.messages import keys  # noqa: E402
from ringmpc.messages.transport import client_config, free_loopback_port  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PLAN_BYTES = 3000  # a 64-step plan, msgpack
LAYOUTS = {  # name: (one session per agent, declared publishers)
    "one session, plain puts": (False, False),
    "one session, publishers": (False, True),
    "a session each, plain puts": (True, False),
    "a session each, publishers": (True, True),
}


def router_cpu_s(pid: int) -> float:
    stat = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(stat[11]) + int(stat[12])) / os.sysconf("SC_CLK_TCK")


def measure(n: int, own_sessions: bool, declared: bool, repeats: int) -> dict:
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    code = (
        "import time, zenoh\nfrom messages.transport import router_config\n"
        f"with zenoh.open(router_config({endpoint!r})):\n    time.sleep(600)\n"
    )
    router = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT)
    sessions, entities = [], []
    try:
        time.sleep(1.0)
        got: queue.SimpleQueue = queue.SimpleQueue()
        handler = zenoh.handlers.Callback(lambda _sample: got.put(1), indirect=False)
        shared = zenoh.open(client_config(endpoint))
        sessions.append(shared)
        for sat in range(n):
            owner = shared
            if own_sessions:
                owner = zenoh.open(client_config(endpoint))
                sessions.append(owner)
            entities.append(owner.declare_subscriber(keys.plans_to("bench", sat), handler))
        sender = zenoh.open(client_config(endpoint))
        sessions.append(sender)
        time.sleep(1.0)
        plan_keys = [keys.plan("bench", sat, ((sat - 1) % n, (sat + 1) % n)) for sat in range(n)]
        block = zenoh.CongestionControl.BLOCK
        # only where they are used: a declared publisher's route also serves plain puts
        pubs = (
            [sender.declare_publisher(k, congestion_control=block) for k in plan_keys]
            if declared
            else [None] * n
        )
        payload = b"x" * PLAN_BYTES
        best = None
        for _ in range(repeats):
            cpu0, t0 = router_cpu_s(router.pid), time.perf_counter()
            for key, pub in zip(plan_keys, pubs, strict=True):
                if declared:
                    pub.put(payload)
                else:
                    sender.put(key, payload, congestion_control=block)
            for _ in range(2 * n):
                got.get(timeout=60)
            row = {"wall_ms": (time.perf_counter() - t0) * 1e3,
                   "router_cpu_s": router_cpu_s(router.pid) - cpu0}  # fmt: skip
            best = row if best is None or row["wall_ms"] < best["wall_ms"] else best
        return best
    finally:
        for entity in entities + [p for p in locals().get("pubs", []) if p is not None]:
            entity.undeclare()
        for session in sessions:
            session.close()
        router.kill()
        router.wait()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--agents", type=lambda t: [int(x) for x in t.split(",")],
                    default=[200, 750, 1500])  # fmt: skip
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    rows = []
    for n in args.agents:
        for name, (own, declared) in LAYOUTS.items():
            rows.append({"agents": n, "layout": name, **measure(n, own, declared, args.repeats)})
            print(rows[-1], file=sys.stderr, flush=True)
    emit({"benchmark": "plan_routing", "plan_bytes": PLAN_BYTES, "rows": rows})


if __name__ == "__main__":
    main()
