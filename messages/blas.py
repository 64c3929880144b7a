"""One BLAS thread in every ringmpc computation, in one process or many.

Results depend on the BLAS thread count in their last bits (measured: positions 8e-7 m apart
after 20 steps of the same run with one and with two OpenBLAS threads), so the in-process run
and the swarm's nodes must agree on it to stay bit-identical; one is also the fastest for our
6x6 to 120x120 matrices (and OpenBLAS's idle workers spin: orchestrator/swarm/launcher.py).
"""

from __future__ import annotations

import functools

import numpy  # noqa: F401  (threadpoolctl limits only the BLAS libraries loaded when called:
import scipy.linalg  # noqa: F401  numpy's and scipy's, each bundling its own OpenBLAS)
from threadpoolctl import threadpool_limits


def one_blas_thread() -> threadpool_limits:
    """Limit BLAS to one thread from now on (or, used as a context manager, until its end)."""
    return threadpool_limits(limits=1, user_api="blas")


@functools.cache  # once per process image: a fork inherits the cache with the limit
def keep_one_blas_thread() -> None:
    """One BLAS thread for the rest of this process and of every process forked from it (the
    limit is the libraries' own state, which a fork copies): a node's first call. Only the first
    call in a process image does the work: threadpoolctl's scan of the loaded libraries costs
    3-4 ms of CPU, which each of a swarm's nodes would pay again after its fork from a server
    that paid it already (orchestrator/swarm/warm.py)."""
    one_blas_thread()
