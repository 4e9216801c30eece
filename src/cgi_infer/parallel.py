"""Process pools for the pipeline's parallel work (segments of a recording, recordings
of a batch)."""

from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor


def single_threaded_blas() -> None:
    """Pool initializer: one BLAS thread per worker process (the workers are the
    parallelism; more threads per worker would only oversubscribe the cores)."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)


def process_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of ``workers`` processes, forked where the platform can (they start with
    cgi already imported), each with single-threaded BLAS."""
    methods = multiprocessing.get_all_start_methods()
    ctx = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
    return ProcessPoolExecutor(
        max_workers=workers, mp_context=ctx, initializer=single_threaded_blas
    )
