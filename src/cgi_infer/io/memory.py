"""Peak memory: giving freed heap pages back to the system between stages."""

from __future__ import annotations

import ctypes


def return_freed_memory() -> None:
    """Give the pages of freed heap memory back to the system (glibc's ``malloc_trim``;
    nothing elsewhere).

    Blocks below glibc's mmap threshold (which it raises up to 32 MiB as large arrays are
    freed) come from its heaps, one per thread, and stay there once freed: a recording's
    1 kHz temporaries and raw streams would stay resident, and every later stage's peak
    (and the forked workers', which start with this process's pages) would stack on top.
    """
    try:
        trim = ctypes.CDLL(None).malloc_trim
    except (OSError, AttributeError, TypeError):  # not glibc (TypeError: Windows)
        return
    trim(0)
