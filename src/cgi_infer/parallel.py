"""Process pools for the pipeline's parallel work (segments of a recording, recordings
of a batch)."""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

#: What inferring a recording imports on first use, beyond what reading one needs: the
#: inference (scipy.optimize, scipy.stats), the synchronisation's filters (scipy.signal)
#: and the worker set-up. Imported once by :func:`preload_pipeline` in a process that
#: forks workers, so that no worker imports them again (about a second each on this
#: machine: with one process per recording that was most of a batch's overhead).
PIPELINE_MODULES = (
    "cgi_infer.core.infer",
    "cgi_infer.core.segment",
    "cgi_infer.core.merge",
    "cgi_infer.core.changepoint",
    "cgi_infer.core.sensor_bias",
    "cgi_infer.io.loading",
    "cgi_infer.io.report",
    "scipy.signal",
    "zstandard",
    "threadpoolctl",
)


def preload_pipeline(modules: tuple[str, ...] = PIPELINE_MODULES) -> None:
    """Import ``modules`` now (those not installed are skipped: their reader or stage
    then reports the missing package as usual)."""
    import importlib

    for name in modules:
        with contextlib.suppress(ImportError):
            importlib.import_module(name)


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
