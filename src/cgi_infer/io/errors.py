"""Errors raised while reading recordings, configs and writing reports."""

from __future__ import annotations

from cgi_infer.errors import CgiError


class IoError(CgiError):
    """Base class of input/output errors. Messages name the file and topic/key."""


class RecordingError(IoError):
    """A recording cannot be read, or holds bad data."""


class ConfigError(IoError):
    """A tool configuration is invalid (unknown or missing key, wrong type, ...)."""


class OutputError(IoError):
    """An output file (report, summary, figure) cannot be written."""
