"""Atomic output: write a temporary file beside the target, then rename.

A reader never sees a half-written report, and an interrupted run leaves either the
old file or the new one, never a truncated one.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from cgi_infer.io.errors import OutputError


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_output(
    path: Path, mode: str = "w", error: type[OutputError] = OutputError
) -> Iterator[IO[Any]]:
    """A handle on a temporary file beside ``path`` (text ``"w"`` or binary ``"wb"``),
    renamed onto ``path`` when the block ends without an exception, else removed.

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
        binary = "b" in mode
        encoding, newline = (None, None) if binary else ("utf-8", "\n")
        with os.fdopen(fd, mode, encoding=encoding, newline=newline) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        tmp.replace(path)
    except OSError as err:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise error(f"{path}: cannot write ({err.strerror or err})") from err
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def write_text_atomic(path: Path, text: str, error: type[OutputError] = OutputError) -> None:
    """Write ``text`` to ``path`` atomically (see :func:`atomic_output`)."""
    with atomic_output(path, "w", error) as handle:
        handle.write(text)
