"""What one Zenoh put costs the putting thread, back to back and alone (issue 13).

A router and two subscribing clients run as processes of their own (loopback, the swarm's
configs); this process declares a publisher per setting and puts a plan-sized payload N times,
either back to back or with a pause after each put (as a lockstep node puts: once, then it
waits for the next step). For each it reports the put's wall time and the main thread's CPU
per put (``time.thread_time``, so the pause itself costs nothing but its wake-up). Prints
JSON.

    python benchmarks/bench_put_cost.py -n 3000 --pause-ms 20
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import zenoh  # noqa: E402
from _common import emit  # noqa: E402

from ringmpc.messages.transport import client_config, free_loopback_port, router_config  # noqa: E402

PAYLOAD_BYTES = 3000  # a DMPC-IS plan: 64 states of 6 floats, encoded
SETTINGS = {
    "block": {"congestion_control": zenoh.CongestionControl.BLOCK},  # the nodes' publishers
    "block+express": {"congestion_control": zenoh.CongestionControl.BLOCK, "express": True},
    "drop": {"congestion_control": zenoh.CongestionControl.DROP},
}


def serve(role: str, endpoint: str, life_s: float) -> None:
    """A child: the router, or a client subscribed to every bench key."""
    config = router_config(endpoint) if role == "router" else client_config(endpoint)
    with zenoh.open(config) as session:
        if role == "sub":
            session.declare_subscriber("bench/**", lambda sample: None)
        time.sleep(life_s)


def measure(pub, n: int, pause_s: float) -> dict:
    payload = bytes(PAYLOAD_BYTES)
    put_s, cpu0 = 0.0, time.thread_time()
    for _ in range(n):
        t0 = time.perf_counter()
        pub.put(payload)
        put_s += time.perf_counter() - t0
        if pause_s:
            time.sleep(pause_s)
    return {
        "puts": n,
        "put_wall_us": 1e6 * put_s / n,
        "main_thread_cpu_us": 1e6 * (time.thread_time() - cpu0) / n,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("-n", type=int, default=3000, help="puts back to back (a tenth paused)")
    ap.add_argument("--pause-ms", type=float, default=20.0, help="the pause after a put")
    args = ap.parse_args()
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    life_s = 30.0 + len(SETTINGS) * (1.0 + args.n * (1e-4 + args.pause_ms * 1e-4))
    me = [sys.executable, __file__]
    children = [subprocess.Popen([*me, "--serve", "router", endpoint, str(life_s)])]
    rows = []
    try:
        time.sleep(1.0)
        children += [
            subprocess.Popen([*me, "--serve", "sub", endpoint, str(life_s)]) for _ in range(2)
        ]
        time.sleep(1.5)  # the subscriptions reach the router
        with zenoh.open(client_config(endpoint)) as session:
            for name, options in SETTINGS.items():
                pub = session.declare_publisher(f"bench/{name}", **options)
                time.sleep(0.5)
                rows.append({
                    "setting": name,
                    "back_to_back": measure(pub, args.n, 0.0),
                    "paused": measure(pub, max(args.n // 10, 1), args.pause_ms / 1e3),
                })  # fmt: skip
                pub.undeclare()
    finally:
        for child in children:
            child.kill()
            child.wait()
    emit({
        "benchmark": "put_cost", "payload_bytes": PAYLOAD_BYTES, "subscribers": 2,
        "pause_ms": args.pause_ms, "settings": rows,
    })  # fmt: skip


if __name__ == "__main__":
    if len(sys.argv) == 5 and sys.argv[1] == "--serve":
        serve(sys.argv[2], sys.argv[3], float(sys.argv[4]))
    else:
        main()
