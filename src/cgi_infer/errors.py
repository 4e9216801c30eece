"""The one exception base class of cgi.

Every error cgi raises on purpose derives from :class:`CgiError`; the CLI turns
it into a one-line message on stderr and exit code 1. Subpackages keep their own
``errors.py`` with subclasses.
"""

from __future__ import annotations


class CgiError(Exception):
    """Base class of all errors cgi raises deliberately (bad input, bad data)."""


#: The longest name (file, topic, frame) an error message shows in full.
MAX_NAME_CHARS = 200
#: The longest error line the command line prints.
MAX_MESSAGE_CHARS = 2000
#: The longest library message an error embeds (see :func:`describe`).
MAX_DETAIL_CHARS = 300

_ESCAPES = {"\n": "\\n", "\r": "\\r", "\t": "\\t"}


def _escape_char(ch: str) -> str:
    code = ord(ch)
    if ch in _ESCAPES:
        return _ESCAPES[ch]
    if code < 0x20 or 0x7F <= code < 0xA0:
        return f"\\x{code:02x}"
    if code in (0x2028, 0x2029):  # Unicode line and paragraph separators
        return f"\\u{code:04x}"
    return ch


def escape_controls(text: str) -> str:
    """``text`` with control characters (newline, escape, NUL, ...) written as ``\\n``,
    ``\\x1b``, ``\\x00``: printed, it stays one line and cannot alter a terminal."""
    if text.isprintable():
        return text
    return "".join(_escape_char(ch) for ch in text)


def truncate(text: str, limit: int) -> str:
    """``text``, or its head and tail around an ellipsis when longer than ``limit``."""
    if len(text) <= limit:
        return text
    keep = max(limit - 1, 2)
    head = keep * 2 // 3
    return f"{text[:head]}…{text[len(text) - (keep - head):]}"


def show(name: object, limit: int = MAX_NAME_CHARS) -> str:
    """A name read from a file or a command line (path, topic, frame) as an error
    message shows it: control characters escaped, at most ``limit`` characters."""
    return truncate(escape_controls(str(name)), limit)


def describe(err: BaseException, limit: int = MAX_DETAIL_CHARS) -> str:
    """A library exception as one line for an error message: whitespace runs (newlines
    of parser messages) collapsed, control characters escaped, at most ``limit``
    characters; the exception's type when it has no message (``MemoryError``)."""
    text = " ".join(str(err).split())
    if not text:
        text = type(err).__name__
        if isinstance(err, MemoryError):
            text = "out of memory (MemoryError)"
    return truncate(escape_controls(text), limit)


def one_line(message: str, limit: int = MAX_MESSAGE_CHARS) -> str:
    """An error message ready to print: one line, controls escaped, bounded length."""
    return truncate(escape_controls(message), limit)
