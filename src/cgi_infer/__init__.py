"""cgi: infer geometric constraints from recorded human demonstrations.

The pipeline as a library (see README)::

    import cgi_infer
    report = cgi_infer.infer("take_07.mcap")      # a cgi_infer.report.Report
"""

from __future__ import annotations

# No `typing` import at run time: the console script imports this package first, and a
# Ctrl-C during a slow import would end in a traceback before `cgi` can catch it.
TYPE_CHECKING = False
if TYPE_CHECKING:
    from typing import Any

__version__ = "0.1.0"

__all__ = ["Report", "__version__", "infer", "load", "run_inference"]

if TYPE_CHECKING:
    from cgi_infer.api import infer, load, run_inference
    from cgi_infer.report import Report


def __getattr__(name: str) -> Any:
    # Imported on first use, so `import cgi_infer` stays cheap.
    if name in ("infer", "load", "run_inference"):
        from cgi_infer import api

        return getattr(api, name)
    if name == "Report":
        from cgi_infer.report import Report

        return Report
    raise AttributeError(f"module 'cgi_infer' has no attribute {name!r}")
