"""The skeleton every node program shares (agents/node.py, agents/host_node.py,
agents/central_node.py, plant/node.py, orchestrator/viewer/node.py and, for its session,
orchestrator/swarm/router_node.py): its main parses the command line (argparse exits with
Exit.USAGE on a bad one), puts BLAS on one thread and reads the node's --config; its run opens
the stop flag (SIGTERM, SIGINT, the orchestrator's death), then the Zenoh session and the bus,
and closes them whatever happens. The node's own work and its exit status are its own."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TypeVar

import zenoh

from ringmpc.messages.config_file import read_config
from ringmpc.messages.log_file import lossy_logs
from ringmpc.messages.names import Exit
from ringmpc.messages.signals import StopFlag
from ringmpc.messages.transport import Bus, client_config

Config = TypeVar("Config")  # the node's config class


def node_main(
    parser: argparse.ArgumentParser,
    config_type: type[Config],
    run: Callable[[Config, argparse.Namespace], int],
    argv: list[str] | None = None,
    one_blas_thread: bool = True,
) -> int:
    """``run(config, args)``'s exit status, ``config`` the ``config_type`` read from
    ``--config``. ``one_blas_thread``: as every node that computes (the results depend on
    the BLAS thread count); the viewer computes nothing, and loads no scipy."""
    args = parser.parse_args(argv)
    if one_blas_thread:
        from ringmpc.messages.blas import keep_one_blas_thread  # numpy and scipy: not the viewer's

        keep_one_blas_thread()
    try:
        return run(read_config(args.config, config_type), args)
    except MemoryError:  # a memory or address-space limit: one line, not a traceback
        print(f"{parser.prog}: out of memory (a memory or address-space limit)", file=sys.stderr)
        return Exit.FAILED


@contextmanager
def node_session(config: Callable[[], zenoh.Config]) -> Iterator[tuple[zenoh.Session, StopFlag]]:
    """The stop flag, installed (for good: a signal after the session's end is still a
    stop, not a kill), then a Zenoh session with ``config()``, made once the flag is up."""
    lossy_logs()  # a full disk costs the log its lines, never the node its run
    stop = StopFlag().install()
    with zenoh.open(config()) as session:
        yield session, stop


@contextmanager
def client_bus(connect: str) -> Iterator[tuple[Bus, StopFlag]]:
    """A client of the router at ``connect``: its bus (closed at the end) and the stop flag."""
    with node_session(lambda: client_config(connect)) as (session, stop):
        bus = Bus(session)
        try:
            yield bus, stop
        finally:
            bus.close()
