"""Errors raised by the numerical core."""

from __future__ import annotations

from cgi_infer.errors import CgiError


class CoreError(CgiError):
    """Invalid numerical input to the core (non-finite values, wrong shapes)."""


class NonFiniteInputError(CoreError):
    """An input array holds NaN or infinite values."""
