"""``cgi eval TRUTH.json REPORTS_DIR [--out FILE]...``: score reports against truth.

Reads the truth file (``docs/format.md``, "Truth file") and ``REPORTS_DIR/<recording stem>.json`` for
each of its entries, prints a readable summary on stdout and, with ``--out``, writes it
as JSON (``.json``) or Markdown (``.md``); ``--out`` may be given several times.
Warnings (missing reports) go to stderr.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cgi_infer.cli.app import app
from cgi_infer.cli.choices import EVAL_OUTPUT_SUFFIXES
from cgi_infer.cli.options import out_format
from cgi_infer.errors import CgiError


@app.command("eval")
def eval_command(
    truth: Annotated[
        Path,
        typer.Argument(help="Truth file (JSON list, see docs/format.md).", metavar="TRUTH.json"),
    ],
    reports_dir: Annotated[
        Path,
        typer.Argument(
            help="Folder of reports, one <recording stem>.json per recording.",
            metavar="REPORTS_DIR",
        ),
    ],
    out: Annotated[
        list[Path] | None,
        typer.Option(
            "--out",
            help="Also write the scores to FILE: JSON (.json) or Markdown (.md). Repeatable.",
            metavar="FILE",
        ),
    ] = None,
    min_iou: Annotated[
        float,
        typer.Option(
            "--min-iou",
            help="Temporal IoU (0 < x <= 1) a reported segment needs to match a truth segment.",
        ),
    ] = 0.5,
    fail_under: Annotated[
        float | None,
        typer.Option(
            "--fail-under",
            min=0.0,
            max=1.0,
            help="Exit 1 when the overall accuracy (0-1) is below this (CI).",
        ),
    ] = None,
    fail_under_type: Annotated[
        list[str] | None,
        typer.Option(
            "--fail-under-type",
            help="TYPE=ACC: exit 1 when that type's accuracy (0-1) is below ACC. Repeatable.",
            metavar="TYPE=ACC",
        ),
    ] = None,
) -> None:
    """Score reports against a truth file: accuracy, confusion, segmentation, errors."""
    if not 0.0 < min_iou <= 1.0:
        raise typer.BadParameter(f"{min_iou} is not in (0, 1]", param_hint="--min-iou")
    per_type: dict[str, float] = {}
    for item in fail_under_type or []:
        name, _, value = item.partition("=")
        try:
            per_type[name.strip()] = float(value)
        except ValueError:
            raise typer.BadParameter(f"{item!r}: expected TYPE=ACC, e.g. planar=0.9",
                                     param_hint="--fail-under-type") from None
        if not 0.0 <= per_type[name.strip()] <= 1.0:
            raise typer.BadParameter(f"{item!r}: ACC must be within [0, 1]",
                                     param_hint="--fail-under-type")
    outputs = list(out or [])
    for path in outputs:
        out_format(path, EVAL_OUTPUT_SUFFIXES)

    from cgi_infer.core.evaluate import evaluate
    from cgi_infer.io.evaluation import (
        load_reports,
        load_truth,
        render_text,
        report_starts,
        write_outputs,
    )
    from cgi_infer.io.files import check_output_file

    for path in outputs:
        check_output_file(path)
    entries = load_truth(truth)
    reports = load_reports(reports_dir, entries)
    if entries and all(r is None for r in reports.values()):  # a wrong folder, not 0 %
        raise CgiError(f"{reports_dir}: no report for any of the {len(entries)} recordings "
                       f"of {truth}")
    result = evaluate(entries, reports, min_iou=min_iou)
    for file in result.missing_reports:
        typer.echo(f"cgi eval: warning: no report for {file} in {reports_dir}", err=True)
    starts = report_starts(reports_dir, entries)
    write_outputs(result, outputs, truth_path=str(truth), reports_dir=str(reports_dir),
                  starts=starts)
    typer.echo(render_text(result, truth_path=str(truth), reports_dir=str(reports_dir),
                           starts=starts), nl=False)
    failed = []
    if fail_under is not None and (result.accuracy or 0.0) < fail_under:
        failed.append(f"accuracy {100 * (result.accuracy or 0.0):.1f} % < "
                      f"{100 * fail_under:.1f} %")
    accuracy = {t.type: t.accuracy for t in result.per_type}
    for name, limit in per_type.items():
        if name not in accuracy:
            failed.append(f"{name}: no truth segment of that type")
        elif accuracy[name] < limit:
            failed.append(f"{name} accuracy {100 * accuracy[name]:.1f} % < {100 * limit:.1f} %")
    if failed:
        raise CgiError(f"{reports_dir}: below --fail-under: " + "; ".join(failed))
