"""The options every node process shares, declared once: the run, the router, the config."""

from __future__ import annotations

import argparse
from pathlib import Path

from ringmpc.messages import keys


def run_id(text: str) -> str:
    try:
        return keys.check_run(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def id_list(text: str) -> list[int]:
    parts = [p.strip() for p in text.split(",")]
    try:
        ids = [int(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"must be comma-separated integers, got {text!r}"
        ) from None
    if any(i < 0 for i in ids):
        raise argparse.ArgumentTypeError(f"ids must be >= 0, got {text!r}")
    if len(set(ids)) != len(ids):
        raise argparse.ArgumentTypeError(f"duplicate ids in {text!r}")
    return ids


def endpoint(text: str) -> str:
    if not text.startswith(("tcp/", "udp/", "quic/", "tls/", "unixsock-stream/")):
        raise argparse.ArgumentTypeError(
            f"must be a Zenoh endpoint such as tcp/HOST:PORT, got {text!r}"
        )
    return text


def node_parser(prog: str, description: str | None) -> argparse.ArgumentParser:
    """A node's parser with --run, --connect and --config; the node adds its identity."""
    ap = argparse.ArgumentParser(prog=prog, description=description)
    ap.add_argument("--run", required=True, type=run_id, help="run id (key-space prefix)")
    ap.add_argument("--connect", required=True, help="router endpoint, e.g. tcp/127.0.0.1:7447")
    ap.add_argument(
        "--config", required=True, type=Path, metavar="FILE.json",
        help="the node's typed configuration (written by `ringmpc swarm` for each run)",
    )  # fmt: skip
    return ap
