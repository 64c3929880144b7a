"""The floor of a lockstep step on one host: a message round trip through the Zenoh router.

Two client processes forked from the warm server (as swarm nodes are) and a router process,
on loopback, with the swarm's own configs and Bus: one puts a small message, the other answers
as soon as it arrives, N times. A swarm step needs at least two such hops in sequence (the
plant's sensing to an agent, the agent's command back), three with DMPC-IS's plans. Reports
the round-trip median, p95 and max, with and without a plan-sized payload.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import zenoh

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import emit, stats_ms  # noqa: E402

from ringmpc.messages.transport import client_config, free_loopback_port  # noqa: E402
from ringmpc.orchestrator.swarm.launcher import ForkedProcess  # noqa: E402


def echo(endpoint: str, n: int) -> None:
    """In the answering process: every ping back as a pong."""
    with zenoh.open(client_config(endpoint)) as session:
        pong = session.declare_publisher("bench/pong")
        done = []

        def on_ping(sample: zenoh.Sample) -> None:
            pong.put(sample.payload.to_bytes())
            done.append(1)

        keep = [  # undeclared when dropped
            session.declare_subscriber("bench/ping", on_ping),
            session.liveliness().declare_token("bench/alive/echo"),
        ]
        until = time.monotonic() + 120
        while len(done) < n and time.monotonic() < until:
            time.sleep(0.01)
        del keep


def measure(session: zenoh.Session, n: int, size: int) -> list[float]:
    import queue

    arrived: queue.SimpleQueue = queue.SimpleQueue()
    sub = session.declare_subscriber("bench/pong", lambda s: arrived.put(time.perf_counter()))
    ping = session.declare_publisher("bench/ping")
    payload = bytes(size)
    rtts = []
    for _ in range(n):
        t0 = time.perf_counter()
        ping.put(payload)
        rtts.append(arrived.get(timeout=10) - t0)
    sub.undeclare()
    ping.undeclare()
    return rtts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("-n", type=int, default=500)
    n = ap.parse_args().n
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp)
        router = ForkedProcess(
            ["-m", "ringmpc.orchestrator.swarm.router_node", "--listen", endpoint],
            {},
            log / "r.log",
        )
        peer = ForkedProcess(
            ["-m", "bench_round_trip", "--echo", endpoint, str(2 * n + 40)], {}, log / "e.log"
        )
        try:
            with zenoh.open(client_config(endpoint)) as session:
                until = time.monotonic() + 60
                while not list(session.liveliness().get("bench/alive/**")):
                    time.sleep(0.05)
                    if time.monotonic() > until:
                        raise SystemExit(f"no echo process: {(log / 'e.log').read_text()}")
                measure(session, 20, 16)  # warm-up
                small = measure(session, n, 16)
                plan = measure(session, n, 1024)  # a DMPC-IS plan: 20 x 6 float64 + keys
            emit({
                "benchmark": "round_trip_through_router",
                "round_trip_16_bytes": stats_ms(small),
                "round_trip_1_kib": stats_ms(plan),
            })  # fmt: skip
        finally:
            for proc in (peer, router):
                proc.kill()
                proc.wait(10)


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "--echo":
        echo(sys.argv[2], int(sys.argv[3]))
    else:
        main()
