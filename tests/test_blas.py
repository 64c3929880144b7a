"""Every computation runs BLAS on one thread (messages/blas.py): the run's result does not
depend on the caller's BLAS threads, and the caller gets its own setting back."""

from __future__ import annotations

import numpy as np
from threadpoolctl import threadpool_info, threadpool_limits

from ringmpc.messages.blas import one_blas_thread
from ringmpc.orchestrator.sim.runner import run_in_process
from tests.test_swarm import small


def blas_threads() -> set[int]:
    return {lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"}


def test_one_blas_thread_covers_numpys_and_scipys_libraries():
    with one_blas_thread():
        assert blas_threads() == {1}
        assert sum(lib["user_api"] == "blas" for lib in threadpool_info()) >= 1


def test_the_run_is_the_same_whatever_blas_threads_the_caller_runs():
    scenario = small("dmpc-is", steps=20)
    runs = []
    for threads in (1, 2):
        with threadpool_limits(limits=threads, user_api="blas"):
            runs.append(run_in_process(scenario).traces)
            assert blas_threads() == {threads}, "the caller's setting is back after the run"
    np.testing.assert_array_equal(runs[0].eci_m, runs[1].eci_m)
    np.testing.assert_array_equal(runs[0].accel_rtn_m_s2, runs[1].accel_rtn_m_s2)


def test_keep_one_blas_thread_keeps_the_limit_and_is_done_once_per_process_image():
    import ringmpc.messages.blas as blas

    with threadpool_limits(limits=2, user_api="blas"):  # the limit is back after this test
        blas.keep_one_blas_thread.cache_clear()
        try:
            blas.keep_one_blas_thread()
            assert blas_threads() == {1}
            threadpool_limits(limits=2, user_api="blas")
            blas.keep_one_blas_thread()  # done already in this image: nothing scanned again
            assert blas_threads() == {2}
        finally:
            blas.keep_one_blas_thread.cache_clear()
            blas.keep_one_blas_thread()  # as conftest leaves it: limited, and remembered
