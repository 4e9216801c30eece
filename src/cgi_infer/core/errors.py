"""Errors raised by the numerical core."""

from __future__ import annotations

from cgi_infer.errors import CgiError


class CoreError(CgiError):
    """Invalid numerical input to the core (non-finite values, wrong shapes)."""


class NonFiniteInputError(CoreError):
    """An input array holds NaN or infinite values."""


class InvalidOptionError(CoreError, ValueError):
    """An inference option out of its range or not one of its choices (also a
    ``ValueError``, so option checks that catch those keep working)."""


class InvalidParametersError(CoreError, ValueError):
    """Constraint parameters that do not describe a model (missing, non-finite, or
    needing a reference pose that was not given)."""
