"""``cgi infer RECORDING``: one recording in, one report out (``docs/format.md``)."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Annotated

import typer

from cgi_infer.cli.app import app
from cgi_infer.cli.choices import REPORT_FORMATS
from cgi_infer.cli.options import (
    ConfigOption,
    RecordingArgument,
    ToolOption,
    config_note,
    out_format,
)
from cgi_infer.errors import one_line

# The library (numpy, scipy) is imported inside the command: `cgi --help` stays quick.
Window = tuple[float, float]


def parse_window(text: str) -> tuple[Window, bool]:
    """``A:B`` (seconds on the recording's clock) or ``+A:+B`` (from its first sample)."""
    parts = text.split(":")
    if len(parts) != 2:
        raise typer.BadParameter(f"{text!r}: expected START:END (seconds), e.g. 3.5:9 or +3.5:+9")
    relative = [p.strip().startswith("+") for p in parts]
    if relative[0] != relative[1]:
        raise typer.BadParameter(f"{text!r}: mark both ends relative (+A:+B) or neither")
    try:
        start, end = (float(p.strip().lstrip("+")) for p in parts)
    except ValueError as err:
        raise typer.BadParameter(f"{text!r}: START and END must be numbers") from err
    return (start, end), relative[0]


def note(message: str, quiet: bool) -> None:
    """Lines on stderr unless ``--quiet`` (control characters of names escaped, each line
    of bounded length)."""
    if not quiet:
        print("\n".join(one_line(line) for line in message.split("\n")), file=sys.stderr)


@app.command("infer")
def infer_command(
    recording: RecordingArgument,
    config: ConfigOption = None,
    tool: ToolOption = None,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            "-o",
            help="Write the report here (.json, .yaml or .yml; its folder must exist); default: JSON on stdout.",
        ),
    ] = None,
    fmt: Annotated[
        str | None,
        typer.Option(
            "--format", help="json or yaml: the format of an --out without a .json/.yaml/.yml suffix (one that says otherwise is refused); default: from the suffix; json on stdout."
        ),
    ] = None,
    whole: Annotated[
        bool, typer.Option("--whole", help="No segmentation: the whole recording is one segment.")
    ] = False,
    window: Annotated[
        list[str] | None,
        typer.Option(
            "--window",
            help="Infer this window only, START:END seconds on the recording's clock or +START:+END from its first sample; repeatable.",
        ),
    ] = None,
    quiet: Annotated[
        bool, typer.Option("--quiet", "-q", help="Nothing on stderr but errors.")
    ] = False,
    verbose: Annotated[
        bool, typer.Option("--verbose", "-v", help="Also every candidate's votes on stderr.")
    ] = False,
    jobs: Annotated[
        int,
        typer.Option("--jobs", "-j", min=1, help="Use this many cores: sensors in parallel threads, segments in parallel processes (default: all cores)."),
    ] = os.cpu_count() or 1,
) -> None:
    """Infer the constraints of one recording and write its report."""
    if whole and window:
        raise typer.BadParameter("--whole and --window exclude each other")
    if fmt is not None and fmt not in ("json", "yaml"):
        raise typer.BadParameter(f"--format {fmt!r}: use json or yaml")
    windows: list[Window] = []
    relative_flags: set[bool] = set()
    for text in window or []:
        w, rel = parse_window(text)
        windows.append(w)
        relative_flags.add(rel)
    if len(relative_flags) > 1:
        raise typer.BadParameter("--window: use absolute or relative (+A:+B) windows, not both")
    out_fmt = out_format(out, REPORT_FORMATS, fmt) if out is not None else (fmt or "json")
    relative = bool(relative_flags) and next(iter(relative_flags))

    from cgi_infer.api import load, run_inference
    from cgi_infer.io.config import sibling_config_path
    from cgi_infer.io.files import check_output_file, refuse_overwrite
    from cgi_infer.io.report import render_report, summary_table, write_report

    if out is not None:
        inputs = [(recording, "recording"), (sibling_config_path(recording), "recording's config")]
        inputs += [(Path(c), "config") for c in (config, tool) if c is not None]
        if recording.is_dir():  # a ROS 2 bag: its metadata and storage files
            inputs += [(child, "recording's file") for child in recording.iterdir()]
        refuse_overwrite(out, inputs)
        check_output_file(out)  # before the (possibly long) inference

    loaded = load(recording, config, tool=tool, jobs=jobs)
    note(f"cgi: {recording}: config {config_note(loaded, config is not None or tool is not None)}", quiet)
    for warning in loaded.summary.warnings:
        note(one_line(f"cgi: warning: {warning}"), quiet)

    def progress(done: int, total: int) -> None:
        if verbose and total:
            note(f"cgi: inferred segment {done}/{total}", quiet)

    run = run_inference(
        loaded,
        whole=whole,
        windows=windows or None,
        relative_windows=relative,
        recording_name=str(recording),
        progress=progress,
        jobs=jobs,
    )
    report = run.report
    if out is None:
        sys.stdout.write(render_report(report, out_fmt))
        sys.stdout.flush()
    else:
        write_report(report, out, out_fmt)
        note(f"cgi: wrote {out}", quiet)
    note(summary_table(report), quiet)
    if verbose and not quiet:
        for i, seg in enumerate(report.segments):
            counts = ", ".join(
                f"{c.constraint} {c.eligible} (p {c.position_ok}, f {c.force_ok}, "
                f"n {c.moment_ok})"
                for c in seg.candidates
            )
            note(f"  segment {i} votes: {counts}", quiet)
