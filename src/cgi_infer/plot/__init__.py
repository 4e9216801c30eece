"""Figures of a recording and its report (``cgi plot``); needs the ``plot`` extra.

Importing this package does not import matplotlib; the figure functions do, lazily.
"""

from __future__ import annotations

from cgi_infer.io.report import ReportFileError, read_report
from cgi_infer.plot.figures import (
    FIGURES,
    FORMATS,
    MatplotlibMissingError,
    PlotError,
    ReportMismatchError,
    SamplingCurve,
    check_report_matches,
    draw_figures,
    errors_figure,
    figure_path,
    plot_run,
    require_matplotlib,
    run_for_plot,
    sampling_curve,
    sampling_figure,
    save_figure,
    timeline_figure,
    trajectory_figure,
)

__all__ = [
    "FIGURES",
    "FORMATS",
    "MatplotlibMissingError",
    "PlotError",
    "ReportFileError",
    "ReportMismatchError",
    "SamplingCurve",
    "check_report_matches",
    "draw_figures",
    "errors_figure",
    "figure_path",
    "plot_run",
    "read_report",
    "require_matplotlib",
    "run_for_plot",
    "sampling_curve",
    "sampling_figure",
    "save_figure",
    "timeline_figure",
    "trajectory_figure",
]
