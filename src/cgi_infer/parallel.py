"""Process pools for the pipeline's parallel work (segments of a recording, recordings
of a batch)."""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor


def single_threaded_blas(parent: int | None = None) -> None:
    """Pool initializer: one BLAS thread per worker process (the workers are the
    parallelism; more threads per worker would only oversubscribe the cores); with
    ``parent``, the worker also ends when that process does (:func:`die_with_parent`)."""
    from threadpoolctl import threadpool_limits

    if parent is not None:
        import signal

        signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
        die_with_parent(parent)
    threadpool_limits(1)


def die_with_parent(parent: int) -> None:
    """Make this worker process end when ``parent`` does: PR_SET_PDEATHSIG on Linux, and
    everywhere a thread that watches the parent pid."""
    import signal
    import threading

    if sys.platform.startswith("linux"):
        with contextlib.suppress(Exception):  # no libc prctl: the watch thread still works
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG = 1

    def watch() -> None:
        while True:
            if os.getppid() != parent:
                os._exit(1)
            time.sleep(0.5)

    if os.getppid() != parent:  # died between fork and prctl
        os._exit(1)
    threading.Thread(target=watch, name="cgi-parent-watch", daemon=True).start()


def process_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of ``workers`` processes, forked where the platform can (they start with
    cgi already imported), each with single-threaded BLAS."""
    methods = multiprocessing.get_all_start_methods()
    ctx = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
    return ProcessPoolExecutor(
        max_workers=workers, mp_context=ctx, initializer=single_threaded_blas,
        initargs=(os.getpid(),),
    )
