"""Names the command line offers as choices or in help texts, without the library.

The commands' modules are imported whenever ``cgi`` builds its app (``cgi --help`` too),
so what their option declarations need must not import numpy or scipy. These copy
constants of heavy modules; ``tests/cli/test_startup.py`` checks that the two agree.
"""

from __future__ import annotations

from cgi_infer.core.constraint_types import CONSTRAINT_TYPES

#: Simulated tools (``cgi_infer.core.sim.demonstration.TOOLS``).
SIM_TOOLS: tuple[str, ...] = ("instrumented_tongs", "constraint_sabre")

#: ``cgi simulate --format`` -> suffix (``cgi_infer.io.demonstrations.RECORDING_FORMATS``).
RECORDING_FORMATS: dict[str, str] = {
    "mcap": ".mcap",
    "mcap-ros1": ".mcap",
    "ros1bag": ".bag",
    "ros2bag": "",
    "csv": ".csv",
    "csv-topics": "",
}

#: ``cgi infer --out`` suffix -> report format (``cgi_infer.io.report.REPORT_FORMATS``).
REPORT_FORMATS: dict[str, str] = {".json": "json", ".yaml": "yaml", ".yml": "yaml"}

#: ``cgi eval --out`` suffix -> format (``cgi_infer.io.evaluation.OUTPUT_SUFFIXES``).
EVAL_OUTPUT_SUFFIXES: dict[str, str] = {".json": "json", ".md": "markdown"}

__all__ = ["CONSTRAINT_TYPES", "EVAL_OUTPUT_SUFFIXES", "RECORDING_FORMATS", "REPORT_FORMATS",
           "SIM_TOOLS"]
