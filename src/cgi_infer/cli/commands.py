"""Imports every command module so each registers itself on the typer app."""

from __future__ import annotations

from cgi_infer.cli import annotate as _annotate  # noqa: F401
from cgi_infer.cli import batch as _batch  # noqa: F401
from cgi_infer.cli import calibrate as _calibrate  # noqa: F401
from cgi_infer.cli import diff as _diff  # noqa: F401
from cgi_infer.cli import eval as _eval  # noqa: F401
from cgi_infer.cli import infer as _infer  # noqa: F401
from cgi_infer.cli import inspect as _inspect  # noqa: F401
from cgi_infer.cli import plot as _plot  # noqa: F401
from cgi_infer.cli import simulate as _simulate  # noqa: F401
