"""Names the command line offers as choices or in help texts, without the library.

The commands' modules are imported whenever ``cgi`` builds its app (``cgi --help`` too),
so what their option declarations need must not import numpy or scipy. The format names
come from :mod:`cgi_infer.io.formats` (light); the simulated tools are a copy of
``cgi_infer.core.sim.demonstration.TOOLS`` (``tests/cli/test_startup.py`` checks that the
two agree).
"""

from __future__ import annotations

from cgi_infer.core.constraint_types import CONSTRAINT_TYPES
from cgi_infer.io.formats import EVAL_OUTPUT_SUFFIXES, RECORDING_FORMATS, REPORT_FORMATS

#: Simulated tools (``cgi_infer.core.sim.demonstration.TOOLS``).
SIM_TOOLS: tuple[str, ...] = ("instrumented_tongs", "constraint_sabre")

__all__ = ["CONSTRAINT_TYPES", "EVAL_OUTPUT_SUFFIXES", "RECORDING_FORMATS", "REPORT_FORMATS",
           "SIM_TOOLS"]
