"""Time stamps: integer nanoseconds inside the program, float seconds in reports."""

from __future__ import annotations

from decimal import Decimal

NS_PER_S = 1_000_000_000


def seconds_to_ns(seconds: float) -> int:
    """Integer ns of a time in seconds as written (``1700000019.95`` -> ...950000000 ns):
    through the float's shortest decimal form, so epoch times keep their last digits
    (``round(seconds * 1e9)`` would be some 100 ns off at 1.7e9 s)."""
    return int((Decimal(repr(float(seconds))) * NS_PER_S).to_integral_value())


def ns_to_seconds(t_ns: int) -> float:
    """Int nanoseconds -> float seconds."""
    return t_ns / NS_PER_S
