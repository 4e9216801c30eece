"""Atomic output: write a temporary file beside the target, then rename.

A reader never sees a half-written report, and an interrupted run leaves either the
old file or the new one, never a truncated one.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

from cgi_infer.io.errors import OutputError


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text_atomic(path: Path, text: str, error: type[OutputError] = OutputError) -> None:
    """Write ``text`` to ``path`` via a temporary file in the same folder and a rename.

    Raises ``error`` (an :class:`OutputError`) naming the file when the folder is
    missing or not writable; nothing is left behind.
    """
    path = Path(path)
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as err:
        raise error(f"{path}: cannot write ({err.strerror or err})") from err
    tmp = Path(tmp_name)
    try:
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual mode
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as handle:
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())
        tmp.replace(path)
    except OSError as err:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise error(f"{path}: cannot write ({err.strerror or err})") from err
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
