"""Checks on the files cgi reads and writes: inputs must be regular files (or bag
directories), outputs must not be an input."""

from __future__ import annotations

import os
import stat
from collections.abc import Iterable
from pathlib import Path

from cgi_infer.errors import CgiError, describe
from cgi_infer.io.errors import OutputError, RecordingError


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "a special file"


def stat_input(path: Path, error: type[CgiError] = RecordingError) -> os.stat_result:
    """``path``'s status (symbolic links followed); ``error`` when it is missing or
    cannot be read."""
    try:
        return Path(path).stat()
    except FileNotFoundError as err:
        raise error(f"{path}: no such file or directory") from err
    except OSError as err:
        raise error(f"{path}: cannot read: {err.strerror or describe(err)}") from err


def check_regular(path: Path, what: str = "recording",
                  error: type[CgiError] = RecordingError) -> None:
    """Raise ``error`` unless ``path`` (symbolic links followed) is a regular file.

    A FIFO would block the read forever, ``/dev/zero`` would fill the memory: such inputs
    are refused before a byte is read.
    """
    st = stat_input(path, error)
    if stat.S_ISDIR(st.st_mode):
        raise error(f"{path}: is a directory, not a {what} file")
    if not stat.S_ISREG(st.st_mode):
        raise error(f"{path}: is {_kind(st.st_mode)}, not a regular {what} file (only "
                    "regular files are read)")


def same_file(a: Path, b: Path) -> bool:
    """``a`` and ``b`` name the same file (through links, ``..``, case-folding file
    systems); False when either does not exist yet and their resolved paths differ."""
    try:
        return Path(a).samefile(b)
    except OSError:
        pass
    try:
        return Path(a).resolve() == Path(b).resolve()
    except (OSError, RuntimeError):
        return False


def refuse_overwrite(out: Path, inputs: Iterable[tuple[Path, str]]) -> None:
    """Raise :class:`OutputError` when ``out`` is one of ``inputs`` ((path, role) pairs,
    e.g. the recording and its config): a report must never replace its own input."""
    for path, role in inputs:
        if same_file(out, path):
            raise OutputError(f"{out}: is the {role} ({path}); refusing to overwrite an "
                              "input, choose another --out")


def make_output_dir(out: Path) -> None:
    """Create the output folder ``out`` (and its parents) unless it exists; raise
    :class:`OutputError` naming it when it is a file or cannot be created."""
    out = Path(out)
    if out.is_dir():
        return
    if out.exists() or out.is_symlink():
        raise OutputError(f"{out}: exists and is not a directory; --out must be a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OutputError(f"{out}: cannot create the output folder: "
                          f"{err.strerror or describe(err)}") from err


def check_output_file(out: Path) -> None:
    """Raise :class:`OutputError` naming ``out`` unless its folder exists and is a
    writable directory (checked before any work, so a long run cannot end in a failed
    write), or when ``out`` itself is a directory."""
    out = Path(out)
    parent = out.parent
    try:
        st = parent.stat()
    except FileNotFoundError as err:
        raise OutputError(f"{out}: cannot write: folder {parent} does not exist") from err
    except OSError as err:
        raise OutputError(f"{out}: cannot write: folder {parent}: "
                          f"{err.strerror or describe(err)}") from err
    if not stat.S_ISDIR(st.st_mode):
        raise OutputError(f"{out}: cannot write: {parent} is not a directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"{out}: cannot write: folder {parent} is not writable")
    if out.is_dir():
        raise OutputError(f"{out}: is a directory; --out must name a file")
