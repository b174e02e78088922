"""The BLAS thread pools capped at one thread, for the small dense kernels of every solver.

Used by the interior-point methods (:mod:`edlfunnel.sampled.ipm`), the sampling-SOS
solver and its workers, and the Monte Carlo funnel; it sits below all of them.
"""

from __future__ import annotations

import functools

__all__ = ["single_blas_thread"]


@functools.lru_cache(maxsize=1)
def _blas_controller():
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


def single_blas_thread():
    """A context in which the BLAS thread pools run one thread.

    The kernels of a funnel are a few hundred wide, where extra BLAS threads only contend
    (measured on a 2-core machine: the entry funnel 21x slower with OpenBLAS's default
    threads than with one). The loaded libraries are found once per process: a fresh
    ``threadpool_limits`` scans them again on every call, which cost 10 ms per SDP, a
    third of a Dubins step.
    """
    return _blas_controller().limit(limits=1, user_api="blas")
