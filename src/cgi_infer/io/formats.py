"""File-format names and suffixes, in a module that imports nothing (the command line
offers them as choices without loading the library)."""

from __future__ import annotations

#: ``cgi simulate --format`` name -> file suffix ("" = a directory).
RECORDING_FORMATS: dict[str, str] = {
    "mcap": ".mcap",
    "mcap-ros1": ".mcap",
    "ros1bag": ".bag",
    "ros2bag": "",
    "csv": ".csv",
    "csv-topics": "",
}

#: Report file suffix -> report format (``cgi infer --out``).
REPORT_FORMATS: dict[str, str] = {".json": "json", ".yaml": "yaml", ".yml": "yaml"}

#: ``cgi eval --out`` suffix -> format.
EVAL_OUTPUT_SUFFIXES: dict[str, str] = {".json": "json", ".md": "markdown"}
