"""``cgi plot RECORDING``: figures of a recording and its report (PNG or SVG).

matplotlib is optional: without it the command prints the install hint and exits 1.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from cgi_infer.cli.app import app
from cgi_infer.cli.options import ConfigOption, RecordingArgument, ToolOption, config_note
from cgi_infer.errors import one_line

_FIGURE_CHOICES = ("timeline", "errors", "trajectory", "sampling", "all")


def _figures(requested: list[str] | None) -> list[str]:
    from cgi_infer.plot.figures import FIGURES

    chosen: list[str] = []
    for name in requested or ["all"]:
        if name not in _FIGURE_CHOICES:
            raise typer.BadParameter(
                f"--figure {name!r}: use one of {', '.join(_FIGURE_CHOICES)}"
            )
        for f in FIGURES if name == "all" else (name,):
            if f not in chosen:
                chosen.append(f)
    return [f for f in FIGURES if f in chosen]


@app.command("plot")
def plot_command(
    recording: RecordingArgument,
    out: Annotated[Path, typer.Option("--out", "-o", help="Folder for the figures (created if missing).")],
    report: Annotated[
        Path | None,
        typer.Option(
            "--report",
            "-r",
            help="Report of this recording (JSON/YAML); its segments are plotted. Default: run the inference.",
        ),
    ] = None,
    config: ConfigOption = None,
    tool: ToolOption = None,
    figure: Annotated[
        list[str] | None,
        typer.Option(
            "--figure",
            "-f",
            help="timeline, errors, trajectory, sampling or all (default); repeatable.",
        ),
    ] = None,
    fmt: Annotated[str, typer.Option("--format", help="png or svg.")] = "png",
    segment: Annotated[
        int | None,
        typer.Option("--segment", min=0, help="Per-segment figures of this segment only (0-based)."),
    ] = None,
    dpi: Annotated[int, typer.Option("--dpi", min=10, max=1200, help="Resolution of PNGs.")] = 120,
) -> None:
    """Plot a recording: wrench timeline with segments, per-model errors, 3-D trajectory
    with the fitted geometry, and fit error vs number of samples (files
    OUT/<stem>_<figure>[_<segment>].<format>, each path printed on stderr)."""
    from cgi_infer.core.evaluate import recording_stem
    from cgi_infer.plot.figures import (
        FORMATS,
        MatplotlibMissingError,
        plot_run,
        require_matplotlib,
        run_for_plot,
    )

    if fmt not in FORMATS:
        raise typer.BadParameter(f"--format {fmt!r}: use one of {', '.join(FORMATS)}")
    figures = _figures(figure)
    try:
        require_matplotlib()
    except MatplotlibMissingError as err:
        print(f"cgi: error: {one_line(str(err))}", file=sys.stderr)
        raise typer.Exit(1) from err

    from cgi_infer.api import load
    from cgi_infer.io.errors import OutputError

    loaded = load(recording, config, tool=tool)
    chosen = config is not None or tool is not None
    print(one_line(f"cgi: {recording}: config {config_note(loaded, chosen)}"), file=sys.stderr)
    for warning in loaded.summary.warnings:
        print(one_line(f"cgi: warning: {warning}"), file=sys.stderr)

    def warn(message: str) -> None:
        print(one_line(f"cgi: warning: {report}: {message}"), file=sys.stderr)

    run = run_for_plot(loaded, recording, report, warn=warn)
    if not run.results and any(f != "timeline" for f in figures):
        print(f"cgi: {recording}: no constrained segments; only the timeline has content",
              file=sys.stderr)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OutputError(f"{out}: cannot create folder ({err.strerror or err})") from err
    plot_run(
        run,
        out,
        stem=recording_stem(str(recording)),
        figures=figures,
        fmt=fmt,
        dpi=dpi,
        segment=segment,
        on_written=lambda path: print(f"cgi: wrote {path}", file=sys.stderr),
    )
