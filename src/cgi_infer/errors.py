"""The one exception base class of cgi.

Every error cgi raises on purpose derives from :class:`CgiError`; the CLI turns
it into a one-line message on stderr and exit code 1. Subpackages keep their own
``errors.py`` with subclasses.
"""

from __future__ import annotations


class CgiError(Exception):
    """Base class of all errors cgi raises deliberately (bad input, bad data)."""
